//! `roadcode export`: the reviewed map out of a project.

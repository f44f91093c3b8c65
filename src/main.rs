//! The `roadcode` command line: a thin client of the library. Every command prints its result
//! on stdout (text, or JSON with `--format json`), logs on stderr, and exits 0 on success,
//! 1 on findings (e.g. an evaluation below `--min-f1`), 2 on error.
mod cli;

fn main() {
    std::process::exit(cli::main());
}

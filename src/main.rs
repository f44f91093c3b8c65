//! The `roadcode` command line: a thin client of the library.
fn main() {
    std::process::exit(roadcode_cli());
}

fn roadcode_cli() -> i32 {
    eprintln!("roadcode: command line not wired yet");
    2
}

//! `shoal`: the command line. Parsing and dispatch live in `shoal::cli`.

fn main() {
    std::process::exit(shoal::cli::main());
}

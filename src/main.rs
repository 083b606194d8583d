//! `workcell`: the command line (see `workcell --help`; the commands live in `workcell::cli`).

fn main() -> std::process::ExitCode {
    workcell::cli::main()
}

//! `cargo bench --bench fps [-- OPTIONS]`: `posefm bench OPTIONS`, run as the posefm binary
//! that cargo builds beside this one (in the bench profile, with the tests' dependency
//! features), so that both have one set of options, one report and the same progress lines on
//! stderr; `cargo bench --bench fps -- --help` lists the options.

use std::process::{Command, ExitCode};

fn main() -> ExitCode {
    let posefm = env!("CARGO_BIN_EXE_posefm");
    // Cargo passes --bench to a benchmark without a harness; posefm bench has no such option.
    let args = std::env::args_os().skip(1).filter(|a| a != "--bench");
    match Command::new(posefm).arg("bench").args(args).status() {
        Ok(status) => ExitCode::from(
            status
                .code()
                .and_then(|c| u8::try_from(c).ok())
                .unwrap_or(1),
        ),
        Err(e) => {
            eprintln!("error: cannot run {posefm}: {e}");
            ExitCode::FAILURE
        }
    }
}

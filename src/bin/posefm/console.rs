//! What the command line prints: notes and `wrote` lines on stderr (unless `--quiet`), reports
//! on stdout, and the spinner of a long command.

use std::io::{IsTerminal, Write};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};

use indicatif::ProgressBar;
use posefm::{Error, Result};

/// `--quiet`: no notes, progress or `wrote` lines on stderr.
static QUIET: AtomicBool = AtomicBool::new(false);

/// A line on stderr for the user (a note, what was written), unless `--quiet`.
pub fn inform(line: &str) {
    if !QUIET.load(Ordering::Relaxed) {
        eprintln!("{line}");
    }
}

/// Sets `--quiet`.
pub fn set_quiet(quiet: bool) {
    QUIET.store(quiet, Ordering::Relaxed);
}

/// Whether `--quiet` was given.
pub fn quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// Writes to stdout; a closed pipe (`posefm inspect w | head`) is an error, not a panic.
pub fn out(text: &str) -> Result<()> {
    let mut stdout = std::io::stdout().lock();
    stdout
        .write_all(text.as_bytes())
        .and_then(|_| stdout.flush())
        .map_err(|e| Error::io(Path::new("stdout"), e))
}

/// What a long command is doing, on stderr: a spinner with the current step on a terminal,
/// else a `COMMAND: STEP` line per step; nothing with --quiet.
pub struct Status {
    command: &'static str,
    spinner: Option<ProgressBar>,
}

impl Status {
    pub fn new(command: &'static str) -> Self {
        let spinner = (std::io::stderr().is_terminal() && !quiet()).then(|| {
            let s = ProgressBar::new_spinner();
            s.enable_steady_tick(std::time::Duration::from_millis(120));
            s
        });
        Status { command, spinner }
    }

    pub fn say(&mut self, step: &str) {
        match &self.spinner {
            Some(s) => s.set_message(format!("{}: {step}", self.command)),
            None => inform(&format!("{}: {step}", self.command)),
        }
    }

    pub fn finish(self) {
        if let Some(s) = self.spinner {
            s.finish_and_clear();
        }
    }
}

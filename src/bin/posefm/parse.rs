//! The command line parsed: a [`Cli`], clap's help, or one line of usage error.

use std::ffi::OsString;

use clap::{CommandFactory, Parser};

use crate::run::dataset_kind;
use crate::{Cli, Command};

/// The exit code of a command line that does not parse, as clap's own.
pub const USAGE_ERROR: u8 = 2;

/// Why a command line gives no [`Cli`].
pub enum NotParsed {
    /// `--help`, `--version` or a bare `posefm`: clap prints it and exits.
    Help(clap::Error),
    /// A usage error as one line, for exit code [`USAGE_ERROR`].
    Usage(String),
}

/// Parses the command line. Every value is checked here, by its flag's value parser (or, for
/// `--dataset`'s KIND, right after), so that a malformed value is a usage error like a
/// missing one; what is left for the commands is whether files exist and fit the data.
pub fn parse_command_line(
    args: impl IntoIterator<Item = OsString>,
) -> std::result::Result<Cli, NotParsed> {
    let parsed = Cli::try_parse_from(args).and_then(|cli| check_dataset_kind(&cli).map(|()| cli));
    parsed.map_err(|e| {
        let help = !e.use_stderr()
            || e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand;
        match help {
            true => NotParsed::Help(e),
            false => NotParsed::Usage(one_line_usage_error(&e.render().to_string())),
        }
    })
}

/// `--dataset KIND PATH`'s KIND, which clap cannot check on its own (both values share one
/// value parser).
fn check_dataset_kind(cli: &Cli) -> std::result::Result<(), clap::Error> {
    let Command::Run(args) = &cli.command else {
        return Ok(());
    };
    match args.dataset.as_deref() {
        Some([kind, _]) if dataset_kind(kind).is_none() => {
            let mut command = Cli::command();
            command.build(); // names the subcommand `posefm run` in the usage
            let run = command
                .find_subcommand_mut("run")
                .expect("run is a subcommand");
            Err(run.error(
                clap::error::ErrorKind::InvalidValue,
                format!("invalid value '{kind}' for '--dataset <KIND> <PATH>': expected KIND kitti, tum, tartanair or euroc"),
            ))
        }
        _ => Ok(()),
    }
}

/// clap's usage error (message, tips, usage, each a paragraph) as one line.
fn one_line_usage_error(rendered: &str) -> String {
    let (mut msg, mut rest) = (String::new(), Vec::new());
    for block in rendered
        .split("\n\n")
        .map(str::trim)
        .filter(|b| !b.is_empty())
    {
        if let Some(m) = block.strip_prefix("error:") {
            let mut lines = m.lines().map(str::trim).filter(|l| !l.is_empty());
            msg = lines.next().unwrap_or("").to_string();
            let more: Vec<&str> = lines.collect();
            if !more.is_empty() {
                msg = format!("{} {}", msg, more.join(", "));
            }
        } else if let Some(u) = block.strip_prefix("Usage:") {
            rest.push(format!("usage: {}", u.trim()));
        } else if !block.starts_with("For more information") {
            rest.push(block.lines().map(str::trim).collect::<Vec<_>>().join(" "));
        }
    }
    rest.push("see --help".into());
    format!("{msg} ({})", rest.join("; "))
}

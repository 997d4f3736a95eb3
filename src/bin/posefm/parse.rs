//! The command line parsed: a [`Cli`], clap's help, or one line of usage error.

use std::ffi::OsString;

use clap::{CommandFactory, FromArgMatches};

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
    let parsed = one_line_short_help(Cli::command())
        .try_get_matches_from(args)
        .and_then(|matches| Cli::from_arg_matches(&matches))
        .and_then(|cli| check_dataset_kind(&cli).map(|()| cli))
        .and_then(|cli| check_flow_outputs(&cli).map(|()| cli));
    parsed.map_err(|e| {
        let help = !e.use_stderr()
            || e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand;
        match help {
            true => NotParsed::Help(e),
            false => NotParsed::Usage(one_line_usage_error(&e.render().to_string())),
        }
    })
}

/// `-h` gives one line per option and `--help` the whole text, as clap does for an option whose
/// help has a short and a long form: each option's documentation becomes its long help, and its
/// first sentence its short one.
fn one_line_short_help(command: clap::Command) -> clap::Command {
    command
        .mut_args(|arg| {
            let Some(help) = arg.get_help().map(|h| h.to_string()) else {
                return arg;
            };
            let long = arg.get_long_help().map(|h| h.to_string());
            let short = first_sentence(&help);
            match (short == help, long) {
                (true, None) => arg,
                (_, long) => arg.help(short).long_help(long.unwrap_or(help)),
            }
        })
        .mut_subcommands(one_line_short_help)
}

/// The text up to its first full stop that ends a sentence (one followed by a capital letter
/// or the end), on one line.
fn first_sentence(text: &str) -> String {
    let flat = text.split_whitespace().collect::<Vec<_>>().join(" ");
    let ends = flat.match_indices(". ").find(|(i, _)| {
        flat[i + 2..].starts_with(|c: char| c.is_uppercase() || c == '`' || c == '-')
    });
    match ends {
        Some((i, _)) => flat[..=i].to_string(),
        None => flat,
    }
}

/// `--dataset KIND PATH`'s KIND, which clap cannot check on its own (both values share one
/// value parser).
fn check_dataset_kind(cli: &Cli) -> std::result::Result<(), clap::Error> {
    let Command::Run(args) = &cli.command else {
        return Ok(());
    };
    match args.dataset.as_deref() {
        Some([kind, _]) if dataset_kind(kind).is_none() => Err(subcommand_error(
            "run",
            clap::error::ErrorKind::InvalidValue,
            &format!("invalid value '{kind}' for '--dataset <KIND> <PATH>': expected KIND kitti, tum, tartanair or euroc"),
        )),
        _ => Ok(()),
    }
}

/// `posefm flow` writes a .flo, a picture or both: one of the two is needed, which clap's own
/// message for a missing required flag would not say.
fn check_flow_outputs(cli: &Cli) -> std::result::Result<(), clap::Error> {
    match &cli.command {
        Command::Flow(args) if !args.has_output() => Err(subcommand_error(
            "flow",
            clap::error::ErrorKind::MissingRequiredArgument,
            "one of --out <FILE> (a .flo) and --png <FILE> (a picture) is needed; both may be given",
        )),
        _ => Ok(()),
    }
}

/// A usage error of the subcommand `name`, with its usage line.
fn subcommand_error(name: &str, kind: clap::error::ErrorKind, msg: &str) -> clap::Error {
    let mut command = Cli::command();
    command.build(); // names the subcommand `posefm NAME` in the usage
    let sub = command
        .find_subcommand_mut(name)
        .expect("a subcommand of posefm");
    sub.error(kind, msg)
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

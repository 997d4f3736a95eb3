//! `posefm batch`: command lines of `posefm run` and `posefm merge` read from stdin, one JSON
//! object per line, each answered by one JSON line on stdout, in one process that keeps the
//! last run's weights and engine for the next run with the same ones. The Ray workers of
//! `posefm.ray` (python/posefm/ray.py) each drive one.
//!
//! A request is `{"id": ANY, "args": ["run", ...]}` (or `["merge", OUT, CHUNK...]`), with
//! `"count": true` to answer only how many frames the run would read. The answer has the
//! request's `id`, `ok`, and either the run's `frames`, `pairs`, `seconds`, `device` and
//! `engine_reused`, or `error` (the message `posefm` would print) and `exit` (its exit code).

use std::ffi::OsString;
use std::io::BufRead;
use std::path::Path;
use std::sync::Arc;

use posefm::run::{Engines, Interrupt};
use posefm::{Error, Result};
use serde_json::{json, Value};

use crate::console::{inform, out};
use crate::parse::{parse_command_line, NotParsed, USAGE_ERROR};
use crate::{run, Command};

pub fn batch() -> Result<()> {
    let stop = run::interrupt_handler()?;
    let mut engines = Engines::default();
    for line in std::io::stdin().lock().lines() {
        // An interrupt while waiting for a request ends the batch before the next one.
        if stop.is_requested() {
            return Err(Error::Interrupted("batch: no further request read".into()));
        }
        let line = line.map_err(|e| Error::io(Path::new("stdin"), e))?;
        if line.trim().is_empty() {
            continue;
        }
        let (id, answer) = match serde_json::from_str::<Value>(&line) {
            Ok(request) => (request["id"].clone(), answer(&request, &stop, &mut engines)),
            Err(e) => (
                Value::Null,
                Err(Failure::from(Error::Invalid(format!(
                    "batch: a request is one JSON object per line: {e}"
                )))),
            ),
        };
        let reply = match answer {
            Ok(mut done) => {
                done["ok"] = true.into();
                done["id"] = id;
                done
            }
            Err(Failure { error, exit }) => {
                json!({"id": id, "ok": false, "error": error, "exit": exit})
            }
        };
        out(&format!("{reply}\n"))?;
        if stop.is_requested() {
            return Err(Error::Interrupted("batch: no further request read".into()));
        }
    }
    Ok(())
}

/// A request that failed: the message and exit code `posefm` itself would give.
struct Failure {
    error: String,
    exit: u8,
}

impl From<Error> for Failure {
    fn from(e: Error) -> Failure {
        Failure {
            error: e.to_string(),
            exit: e.exit_code(),
        }
    }
}

fn answer(
    request: &Value,
    stop: &Arc<Interrupt>,
    engines: &mut Engines,
) -> std::result::Result<Value, Failure> {
    let Some(args) = request["args"].as_array() else {
        return Err(Error::Invalid(
            "batch: a request needs \"args\", the command line as a list of strings".into(),
        )
        .into());
    };
    let args: Vec<OsString> = (args.iter())
        .map(|a| a.as_str().map(OsString::from))
        .collect::<Option<_>>()
        .ok_or_else(|| Error::Invalid("batch: \"args\" holds strings only".into()))?;
    let cli = parse_command_line(std::iter::once("posefm".into()).chain(args)).map_err(|e| {
        let error = match e {
            NotParsed::Help(e) => format!("batch: {}", e.render()),
            NotParsed::Usage(line) => line,
        };
        Failure {
            error,
            exit: USAGE_ERROR,
        }
    })?;
    let count = request["count"].as_bool().unwrap_or(false);
    match cli.command {
        Command::Run(args) => {
            let opts = run::options(*args, stop.clone())?;
            if count {
                let seq = posefm::run::load_sequence(
                    &opts.source,
                    opts.intrinsics,
                    &opts.ground_truth,
                    opts.frames,
                )?;
                return Ok(json!({"frames": seq.frames.len()}));
            }
            let summary = posefm::run::run_with(&opts, engines, &mut |event| match event {
                posefm::run::Event::Note(n) => {
                    inform(&format!("note: {}: {n}", opts.out.display()))
                }
                posefm::run::Event::Warning(w) => {
                    eprintln!("warning: {}: {w}", opts.out.display())
                }
                posefm::run::Event::Progress { .. } => {}
            })?;
            Ok(json!({
                "frames": summary.results.timestamps.len(),
                "pairs": summary.results.motions.len(),
                "seconds": summary.seconds,
                "device": summary.device,
                "engine_reused": summary.engine_reused,
            }))
        }
        Command::Merge { out, chunks } if !count => {
            let (results, _) = posefm::run::merge(&out, &chunks)?;
            Ok(json!({"frames": results.timestamps.len(), "pairs": results.motions.len()}))
        }
        _ => Err(Error::Invalid(
            "batch: a request runs `run` or `merge` (`count` goes with `run`)".into(),
        )
        .into()),
    }
}

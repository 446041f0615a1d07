//! The command-line flags every stage of a run shares, flattened into each binary's own arguments
//! (`#[command(flatten)] stage: common::cli::StageArgs`), so they are spelled, checked and
//! documented once.
//!
//! # Exit codes (every binary of the workspace)
//!
//! - `0`: the run ended as asked (including a stop by SIGINT or SIGTERM that a node handles; the
//!   launcher alone exits 130 after an interrupt, as a shell does).
//! - `1`: the run failed: bad input in a file (a scenario, a launch file, a recording), an upstream
//!   that went away, an I/O error. The binary prints one line, `<binary>: error: <what>: <why>`,
//!   through [`crate::telemetry::exit_code`].
//! - `2`: the command line is wrong (an unknown flag, a value out of its range). clap prints the
//!   message and exits; ranges are checked by value parsers, such as [`run_id`] here, not by hand.

use crate::run::RunId;
use std::path::PathBuf;

/// The flags every stage has: which run it belongs to, and where its summary goes.
#[derive(Debug, Clone, clap::Args)]
pub struct StageArgs {
    /// Run id: the iceoryx2 prefix shared by the run's nodes (letters, digits, `_` and `-`; the
    /// physics node makes a fresh one if none is given, the other stages use `default`).
    #[arg(long, value_name = "ID", value_parser = run_id)]
    pub run_id: Option<RunId>,
    /// Write the stage's figures as JSON to this file at exit.
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,
}

impl StageArgs {
    /// The run id given, or `default`.
    pub fn run_or_default(&self) -> RunId {
        self.run_id
            .clone()
            .unwrap_or_else(|| RunId::new("default").expect("`default` is a valid run id"))
    }
}

/// Parses a `--run-id` value (clap value parser).
pub fn run_id(value: &str) -> Result<RunId, String> {
    RunId::new(value).map_err(|e| e.to_string())
}

/// Parses a number of seconds > 0 that a [`std::time::Duration`] holds (clap value parser, as for
/// `--frame-timeout`): a huge value is refused here rather than panicking where it is used.
pub fn positive_seconds(value: &str) -> Result<f64, String> {
    match value.trim().parse::<f64>() {
        Ok(s) if s > 0.0 && std::time::Duration::try_from_secs_f64(s).is_ok() => Ok(s),
        _ => Err(format!("expected a number of seconds > 0, found {value}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        stage: StageArgs,
    }

    #[test]
    fn flags_parse_and_check() {
        let cli = Cli::try_parse_from(["x", "--run-id", "a-1", "--summary", "s.json"]).unwrap();
        assert_eq!(cli.stage.run_or_default(), RunId::new("a-1").unwrap());
        assert_eq!(cli.stage.summary, Some(PathBuf::from("s.json")));
        let cli = Cli::try_parse_from(["x"]).unwrap();
        assert_eq!(cli.stage.run_or_default(), RunId::new("default").unwrap());
        let e = Cli::try_parse_from(["x", "--run-id", "a/b"]).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("--run-id"), "{e}");
    }

    #[test]
    fn positive_seconds_fit_a_duration() {
        assert_eq!(positive_seconds("2.5"), Ok(2.5));
        for bad in ["0", "-1", "NaN", "inf", "1e300", "x"] {
            assert_eq!(
                positive_seconds(bad),
                Err(format!("expected a number of seconds > 0, found {bad}"))
            );
        }
    }
}

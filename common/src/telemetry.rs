//! Logging and signal set-up shared by every binary.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Termination signals received so far (see [`supervisor_termination_flag`]).
static SIGNALS: AtomicUsize = AtomicUsize::new(0);

/// The signals that ask a process to stop: Ctrl-C, a kill, the terminal closing.
const TERMINATION_SIGNALS: [i32; 3] = [
    signal_hook::consts::SIGINT,
    signal_hook::consts::SIGTERM,
    signal_hook::consts::SIGHUP,
];

/// `eprintln!` that never panics: a closed stderr (the reader of a pipe gone, `… 2>&1 | head`)
/// loses the line instead of ending the process with a panic.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        let _ = ::std::writeln!(::std::io::stderr(), $($arg)*);
    }};
}

/// `println!` that never panics on a closed stdout (see [`say!`]).
#[macro_export]
macro_rules! say_out {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        let _ = ::std::writeln!(::std::io::stdout(), $($arg)*);
    }};
}

/// Installs a `tracing` subscriber on stderr, filtered by `RUST_LOG` (default `info`, the Foxglove server at `warn`), with
/// terminal colours only where stderr is a terminal (a log file or a pipe gets plain text), and routes
/// iceoryx2's own log lines into it. iceoryx2 logs at `warn` for conditions our code handles (a
/// service that does not exist yet, a reader that is not connected), so its level defaults to
/// `error`; `IOX2_LOG_LEVEL` raises it.
pub fn init(binary: &str) {
    init_with_writer(binary, std::io::stderr);
}

/// As [`init`], with the lines written through `writer` (the launcher's: above its progress bar).
/// Colours still follow whether stderr is a terminal.
pub fn init_with_writer<W>(binary: &str, writer: W)
where
    W: for<'a> tracing_subscriber::fmt::MakeWriter<'a> + Send + Sync + 'static,
{
    use tracing_subscriber::EnvFilter;
    // The Foxglove server's own start and stop lines repeat ours: only its warnings.
    let filter =
        EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,foxglove=warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(writer)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        // Not `eprintln!` on a write error (a closed stderr): that would panic.
        .log_internal_errors(false)
        .try_init();
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    tracing::debug!(binary, "tracing ready");
}

/// A flag set by SIGINT, SIGTERM or SIGHUP (the terminal closed). Loops check it at their natural
/// boundary (a physics step, a frame) and stop cleanly. A second signal while the flag is set ends
/// the process at once (exit 130), so a hung node can still be interrupted by hand.
pub fn termination_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in TERMINATION_SIGNALS {
        let _ = signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&flag));
        let _ = signal_hook::flag::register(sig, Arc::clone(&flag));
    }
    flag
}

/// As [`termination_flag`], for a process that supervises others (the launcher): a second signal
/// does not end it at once, it is counted ([`signals_received`]), so the supervisor can kill its
/// children at once and still write its summary.
pub fn supervisor_termination_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in TERMINATION_SIGNALS {
        let f = Arc::clone(&flag);
        // SAFETY: the handler only does atomic operations, which are async-signal-safe.
        let _ = unsafe {
            signal_hook::low_level::register(sig, move || {
                SIGNALS.fetch_add(1, Ordering::SeqCst);
                f.store(true, Ordering::SeqCst);
            })
        };
    }
    flag
}

/// Termination signals received by a [`supervisor_termination_flag`] process.
pub fn signals_received() -> usize {
    SIGNALS.load(Ordering::SeqCst)
}

/// Ends a binary's `main` with `result`: success exits 0; an error prints one line,
/// `<binary>: error: {e:#}` (for an `anyhow::Error`, the error and its causes, colon-separated),
/// and exits 1. Never a backtrace, whatever `RUST_BACKTRACE` says (returning an `anyhow::Error` from
/// `main` prints one): the message names the file, argument or stream at fault.
pub fn exit_code<E: std::fmt::Display>(
    binary: &str,
    result: Result<(), E>,
) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            crate::say!("{binary}: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

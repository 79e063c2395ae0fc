//! `sport-viz`: the command line. It parses the arguments and hands them to a command
//! ([`cli`]); the work is in the library.

mod cli;

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    // Die quietly on a closed pipe (`sport-viz ... | head`) like other Unix tools, instead of
    // panicking in println!; but not when streaming to a viewer: a viewer closed mid-stream
    // would kill the run by SIGPIPE on its socket before the saved recording is complete.
    #[cfg(unix)]
    if !cli.streams_to_viewer() {
        // SAFETY: restoring the default disposition of SIGPIPE before any thread starts.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    // Long runs stop at a safe point on Ctrl-C and say how to resume.
    if cli.stops_on_ctrl_c() {
        sport_viz::util::interrupt::install_ctrl_c();
    }
    match cli.run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            // 128 + SIGINT, as a shell reports a run stopped by Ctrl-C.
            if sport_viz::util::interrupt::interrupted() {
                return ExitCode::from(130);
            }
            ExitCode::from(1)
        }
    }
}

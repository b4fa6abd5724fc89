//! Standard output of the commands' reports: a reader that goes away (`wpg sim … | head`)
//! ends the command quietly, where `println!` panics.
//!
//! SIGPIPE stays ignored (Rust's start-up default), so a closed pipe is an `EPIPE` error on
//! the write, not a signal: the same binary runs Zenoh sessions over TCP, and a peer closing
//! its socket must not kill the process.

use std::fmt;
use std::io::{self, Write};

use anyhow::Result;

/// The reader of standard output has gone; the command stops writing and exits successfully.
#[derive(Debug, thiserror::Error)]
#[error("standard output was closed")]
pub struct StdoutClosed;

/// Standard output for `write!` / `writeln!`, which return [`Result`] here (`?` on each line).
pub struct Out;

impl Out {
    /// What `write!` calls: a closed pipe is [`StdoutClosed`], any other failure an error
    /// naming standard output.
    pub fn write_fmt(&mut self, args: fmt::Arguments) -> Result<()> {
        let mut stdout = io::stdout().lock();
        stdout.write_fmt(args).map_err(from_io)?;
        // Standard output is line buffered: flush what follows the last newline now, while a
        // failure can still be reported.
        stdout.flush().map_err(from_io)
    }
}

fn from_io(e: io::Error) -> anyhow::Error {
    if e.kind() == io::ErrorKind::BrokenPipe {
        StdoutClosed.into()
    } else {
        anyhow::Error::new(e).context("writing to standard output")
    }
}

/// Whether `e` is, or was caused by, [`StdoutClosed`].
pub fn closed(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.is::<StdoutClosed>())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_broken_pipe_is_stdout_closed_and_survives_context() {
        let e = from_io(io::Error::from(io::ErrorKind::BrokenPipe)).context("printing the report");
        assert!(closed(&e));
        let other = from_io(io::Error::other("device gone"));
        assert!(!closed(&other));
        assert_eq!(format!("{other:#}"), "writing to standard output: device gone");
    }
}

//! Writing a response within the request's deadline: serialisation counts against the time
//! budget like planning does ([`super::Arrival`]), and a large plan's JSON or CSV is written
//! by a writer that fails as soon as the deadline has passed, instead of finishing a document
//! nobody will be sent.

use std::io;
use std::time::Instant;

/// Bytes written between two looks at the clock: a few tens of microseconds of serde_json's
/// output, so a budget is overrun by at most that much in serialisation.
pub const CHECK_EVERY_BYTES: usize = 64 * 1024;

/// A `Vec<u8>` writer that fails with [`io::ErrorKind::TimedOut`] once `deadline` has passed
/// (looked at every [`CHECK_EVERY_BYTES`]), or once it holds more than `max_bytes`
/// ([`io::ErrorKind::OutOfMemory`]).
#[derive(Debug)]
pub struct DeadlineWriter {
    out: Vec<u8>,
    deadline: Instant,
    max_bytes: usize,
    next_check: usize,
}

impl DeadlineWriter {
    pub fn new(deadline: Instant, max_bytes: usize) -> Self {
        Self {
            out: Vec::new(),
            deadline,
            max_bytes,
            next_check: CHECK_EVERY_BYTES,
        }
    }

    /// What was written.
    pub fn into_inner(self) -> Vec<u8> {
        self.out
    }
}

impl io::Write for DeadlineWriter {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if self.out.len() + buf.len() > self.max_bytes {
            return Err(io::Error::new(
                io::ErrorKind::OutOfMemory,
                "over the response limit",
            ));
        }
        self.out.extend_from_slice(buf);
        if self.out.len() >= self.next_check {
            self.next_check = self.out.len() + CHECK_EVERY_BYTES;
            crate::preempt::point();
            if Instant::now() > self.deadline {
                return Err(io::Error::new(io::ErrorKind::TimedOut, "past the deadline"));
            }
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// Why writing a response stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteStop {
    /// The deadline passed.
    Late,
    /// The response grew over the limit.
    TooLarge,
    /// Anything else (a bug: serialising our own types does not fail otherwise).
    Failed,
}

impl From<&io::Error> for WriteStop {
    fn from(e: &io::Error) -> Self {
        match e.kind() {
            io::ErrorKind::TimedOut => WriteStop::Late,
            io::ErrorKind::OutOfMemory => WriteStop::TooLarge,
            _ => WriteStop::Failed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::time::Duration;

    #[test]
    fn a_writer_past_its_deadline_fails_within_one_check_and_one_over_its_size_at_once() {
        let mut late = DeadlineWriter::new(Instant::now() - Duration::from_millis(1), 1 << 30);
        let chunk = vec![b'x'; 1000];
        let mut written = 0;
        let stop = loop {
            match late.write_all(&chunk) {
                Ok(()) => written += chunk.len(),
                Err(e) => break WriteStop::from(&e),
            }
        };
        assert_eq!(stop, WriteStop::Late);
        assert!(written < CHECK_EVERY_BYTES, "{written}");
        let mut small = DeadlineWriter::new(Instant::now() + Duration::from_secs(60), 10);
        assert!(small.write_all(b"0123456789").is_ok());
        let e = small.write_all(b"x").expect_err("over");
        assert_eq!(WriteStop::from(&e), WriteStop::TooLarge);
        let mut fine = DeadlineWriter::new(Instant::now() + Duration::from_secs(60), 1 << 20);
        serde_json::to_writer(&mut fine, &vec![1.5f64; 10_000]).expect("in time");
        assert!(fine.into_inner().len() > 10_000);
    }
}

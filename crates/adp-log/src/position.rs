//! A stream's position counted from the bytes written, for sinks whose own position
//! says nothing: a character device such as `/dev/null` accepts every seek and answers
//! position 0, and the MCAP writer measures each chunk as the difference of two
//! positions (`end − start`), which would underflow.

use std::io::{Result, Seek, SeekFrom, Write};

/// `inner`, whose position is where its writes and seeks have taken it.
#[derive(Debug)]
pub(crate) struct Positioned<W> {
    inner: W,
    at: u64,
}

impl<W: Seek> Positioned<W> {
    /// Starts at `inner`'s own position (0 for a device).
    pub(crate) fn new(mut inner: W) -> Result<Self> {
        let at = inner.stream_position()?;
        Ok(Positioned { inner, at })
    }
}

impl<W> Positioned<W> {
    pub(crate) fn into_inner(self) -> W {
        self.inner
    }
}

impl<W: Write> Write for Positioned<W> {
    fn write(&mut self, buf: &[u8]) -> Result<usize> {
        let n = self.inner.write(buf)?;
        self.at = self.at.saturating_add(n as u64);
        Ok(n)
    }

    fn flush(&mut self) -> Result<()> {
        self.inner.flush()
    }
}

impl<W: Seek> Seek for Positioned<W> {
    fn seek(&mut self, pos: SeekFrom) -> Result<u64> {
        let target = match pos {
            SeekFrom::Start(n) => n,
            SeekFrom::Current(d) => self.at.checked_add_signed(d).ok_or_else(|| {
                std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    "a seek before the start of the stream",
                )
            })?,
            SeekFrom::End(_) => {
                self.at = self.inner.seek(pos)?;
                return Ok(self.at);
            }
        };
        self.inner.seek(SeekFrom::Start(target))?;
        self.at = target;
        Ok(target)
    }

    fn stream_position(&mut self) -> Result<u64> {
        Ok(self.at)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A device's view of position: every seek succeeds and answers 0.
    struct Null;
    impl Write for Null {
        fn write(&mut self, buf: &[u8]) -> Result<usize> {
            Ok(buf.len())
        }
        fn flush(&mut self) -> Result<()> {
            Ok(())
        }
    }
    impl Seek for Null {
        fn seek(&mut self, _: SeekFrom) -> Result<u64> {
            Ok(0)
        }
    }

    #[test]
    fn positions_follow_the_writes_and_seeks_not_the_device() {
        let mut p = Positioned::new(Null).unwrap();
        p.write_all(&[0; 10]).unwrap();
        assert_eq!(p.stream_position().unwrap(), 10);
        assert_eq!(p.seek(SeekFrom::Start(4)).unwrap(), 4);
        assert_eq!(p.seek(SeekFrom::Current(3)).unwrap(), 7);
        assert!(p.seek(SeekFrom::Current(-8)).is_err());
        p.write_all(&[0; 5]).unwrap();
        assert_eq!(p.stream_position().unwrap(), 12);
    }

    #[test]
    fn on_a_real_stream_positions_are_the_streams() {
        let mut c = std::io::Cursor::new(vec![1u8; 3]);
        c.set_position(3);
        let mut p = Positioned::new(c).unwrap();
        p.write_all(b"abcd").unwrap();
        assert_eq!(p.stream_position().unwrap(), 7);
        p.seek(SeekFrom::Start(1)).unwrap();
        p.write_all(b"Z").unwrap();
        let c = p.into_inner();
        assert_eq!(c.position(), 2);
        assert_eq!(c.into_inner(), b"\x01Z\x01abcd");
    }
}

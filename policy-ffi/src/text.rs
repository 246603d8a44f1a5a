//! Text into a caller's `char` buffer, `snprintf`-style: always NUL-terminated when the buffer
//! has room for anything, truncated when it is short, and the full length reported.

use core::fmt::{self, Write};

/// Counts every byte written and keeps the ones that fit before the terminating NUL.
pub struct CBuf<'a> {
    buf: &'a mut [u8],
    len: usize,
}

impl<'a> CBuf<'a> {
    /// A writer into `buf` (which may be empty).
    pub fn new(buf: &'a mut [u8]) -> Self {
        Self { buf, len: 0 }
    }

    /// Writes the NUL and returns the length the full text has (without the NUL).
    pub fn finish(self) -> usize {
        if let Some(last) = self.buf.len().checked_sub(1) {
            self.buf[self.len.min(last)] = 0;
        }
        self.len
    }

    /// Appends raw bytes (what [`Write::write_str`] does with a string's).
    fn push_bytes(&mut self, bytes: &[u8]) {
        let room = self.buf.len().saturating_sub(1);
        for (i, &b) in bytes.iter().enumerate() {
            let at = self.len + i;
            if at < room {
                self.buf[at] = b;
            }
        }
        self.len += bytes.len();
    }
}

impl Write for CBuf<'_> {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        self.push_bytes(s.as_bytes());
        Ok(())
    }
}

/// Copies the C string `text` into `buf` and returns its length; no formatting machinery, so
/// an image whose only text is the status messages links none.
pub fn copy_into(buf: &mut [u8], text: &core::ffi::CStr) -> usize {
    let mut w = CBuf::new(buf);
    w.push_bytes(text.to_bytes());
    w.finish()
}

/// Writes `args` into `buf` and returns the full length.
pub fn write_into(buf: &mut [u8], args: fmt::Arguments<'_>) -> usize {
    let mut w = CBuf::new(buf);
    // CBuf never fails, and a Display impl that fails leaves what it wrote.
    let _ = w.write_fmt(args);
    w.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncates_terminates_and_reports_the_full_length() {
        let mut b = [0xAAu8; 6];
        assert_eq!(write_into(&mut b, format_args!("{}", 1.5f32)), 3);
        assert_eq!(&b[..4], b"1.5\0");
        assert_eq!(write_into(&mut b, format_args!("abcdefgh")), 8);
        assert_eq!(&b, b"abcde\0");
        assert_eq!(write_into(&mut [], format_args!("abc")), 3);
        let mut one = [7u8];
        assert_eq!(write_into(&mut one, format_args!("abc")), 3);
        assert_eq!(one, [0]);
        let mut b = [0xAAu8; 4];
        assert_eq!(copy_into(&mut b, c"status"), 6);
        assert_eq!(&b, b"sta\0");
        assert_eq!(copy_into(&mut b, c"ok"), 2);
        assert_eq!(&b[..3], b"ok\0");
    }
}

//! Output formatting shared by the images (the format `fixtures/golden/*.txt` holds).

use core::fmt;

/// Comma-separated integers.
pub struct Ints<'a>(pub &'a [i32]);

impl fmt::Display for Ints<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, v) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            write!(f, "{v}")?;
        }
        Ok(())
    }
}

/// Comma-separated floats as `<IEEE-754 bits in hex>/<shortest round-trip decimal>`.
pub struct Floats<'a>(pub &'a [f32]);

impl fmt::Display for Floats<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, v) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            write!(f, "{:08x}/{}", v.to_bits(), v)?;
        }
        Ok(())
    }
}

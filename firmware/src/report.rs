//! Output formatting shared by the images (the format `fixtures/golden/*.txt` holds).

use core::fmt;

use policy_core::actions::policy_action;
use policy_core::fixed::FixedOutput;

/// Prints `<name> action=<a> clamps=<c> q=<ints>` on the semihosting stdout (the line
/// `fixtures/golden/policy-i8*.txt` and `policy-i16.txt` hold).
pub fn print_fixed(name: &str, out: &FixedOutput<9>) {
    cortex_m_semihosting::hprintln!(
        "{} action={} clamps={} q={}",
        name,
        policy_action(&out.q, false),
        out.clamps,
        Ints(&out.q)
    );
}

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

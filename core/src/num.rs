//! Numbers as people read them in messages and reports: at most 12 significant digits (so
//! 14.748000000000001 prints as 14.748), plain decimals for magnitudes in [1e-6, 1e16) and
//! scientific notation outside (so 1e-300 prints as 1e-300, not as 300 digits).

use std::fmt;

/// `x` printed compactly (see the module doc); NaN and the infinities as Rust prints them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compact(pub f64);

impl fmt::Display for Compact {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let x = self.0;
        if !x.is_finite() || x == 0.0 {
            return write!(f, "{x}");
        }
        let r: f64 = format!("{x:.11e}").parse().unwrap_or(x);
        if (1e-6..1e16).contains(&r.abs()) { write!(f, "{r}") } else { write!(f, "{r:e}") }
    }
}

/// Rewrites every decimal number in `text` longer than 16 characters (what `{}` of an f64 of
/// extreme magnitude or with a binary tail gives) as [`Compact`] does; shorter ones, integers
/// of up to 16 digits and everything else are left as they are.
pub fn compact_numbers(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let b = text.as_bytes();
    let mut i = 0;
    while i < b.len() {
        let start = i;
        if b[i].is_ascii_digit() && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_')) {
            while i < b.len() && (b[i].is_ascii_digit() || b[i] == b'.') {
                i += 1;
            }
            let token = text[start..i].trim_end_matches('.');
            let end = start + token.len();
            match token.parse::<f64>() {
                Ok(x) if token.len() > 16 => out.push_str(&Compact(x).to_string()),
                _ => out.push_str(token),
            }
            out.push_str(&text[end..i]);
        } else {
            let c = text[i..].chars().next().unwrap_or(' ');
            out.push(c);
            i += c.len_utf8();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extreme_and_binary_tailed_numbers_print_compactly() {
        assert_eq!(Compact(14.748000000000001).to_string(), "14.748");
        assert_eq!(Compact(1e-300).to_string(), "1e-300");
        assert_eq!(Compact(1e300).to_string(), "1e300");
        assert_eq!(Compact(0.1 + 0.2).to_string(), "0.3");
        assert_eq!(Compact(-2.5).to_string(), "-2.5");
        assert_eq!(Compact(1e-5).to_string(), "0.00001");
        assert_eq!(Compact(f64::NAN).to_string(), "NaN");
        assert_eq!(Compact(0.0).to_string(), "0");
    }

    #[test]
    fn long_numbers_in_text_are_rewritten_and_the_rest_kept() {
        let huge = format!("b = {} is outside [0, 1e3]", 1e-300);
        assert!(huge.len() > 300);
        assert_eq!(compact_numbers(&huge), "b = 1e-300 is outside [0, 1e3]");
        assert_eq!(compact_numbers("t = 14.748000000000001 s."), "t = 14.748 s.");
        assert_eq!(compact_numbers("robot 12, tick 3000, gains[2].k1 0.5"), "robot 12, tick 3000, gains[2].k1 0.5");
        assert_eq!(compact_numbers("ü 1.5 ü"), "ü 1.5 ü");
    }
}

//! The embedded font (DejaVu Sans, Bitstream Vera licence, see
//! assets/DejaVu-LICENSE.txt) and text measuring for wrapping.
//!
//! Embedding keeps PNGs identical on every machine: no system font lookup.

use std::sync::OnceLock;

pub const REGULAR: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
pub const BOLD: &[u8] = include_bytes!("../assets/DejaVuSans-Bold.ttf");
/// The family name inside the embedded files, then fallbacks for browsers
/// showing the SVG on machines without it (Verdana has similar widths).
pub const FONT_FAMILY: &str = "DejaVu Sans, Verdana, sans-serif";

fn face(bold: bool) -> &'static ttf_parser::Face<'static> {
    static R: OnceLock<ttf_parser::Face<'static>> = OnceLock::new();
    static B: OnceLock<ttf_parser::Face<'static>> = OnceLock::new();
    let (cell, data) = if bold { (&B, BOLD) } else { (&R, REGULAR) };
    cell.get_or_init(|| ttf_parser::Face::parse(data, 0).expect("embedded DejaVu font parses"))
}

/// Width in pixels of `s` set at `size` px (advance widths, no kerning).
pub fn text_width(s: &str, size: f64, bold: bool) -> f64 {
    let f = face(bold);
    let units = f.units_per_em() as f64;
    let fallback = f
        .glyph_index('?')
        .and_then(|g| f.glyph_hor_advance(g))
        .unwrap_or(0);
    let total: u32 = s
        .chars()
        .map(|c| {
            f.glyph_index(c)
                .and_then(|g| f.glyph_hor_advance(g))
                .unwrap_or(fallback) as u32
        })
        .sum();
    total as f64 * size / units
}

/// Greedy word wrap to `max_width` px; a word longer than a line gets a line
/// of its own rather than being cut.
pub fn wrap(s: &str, size: f64, bold: bool, max_width: f64) -> Vec<String> {
    let mut lines = Vec::new();
    let mut cur = String::new();
    for word in s.split_whitespace() {
        let candidate = if cur.is_empty() {
            word.to_string()
        } else {
            format!("{cur} {word}")
        };
        if !cur.is_empty() && text_width(&candidate, size, bold) > max_width {
            lines.push(std::mem::replace(&mut cur, word.to_string()));
        } else {
            cur = candidate;
        }
    }
    if !cur.is_empty() {
        lines.push(cur);
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn widths_follow_the_font() {
        // DejaVu Sans: 2048 units/em; 'i' advances 569 units, 'm' 1995.
        assert!((text_width("i", 2048.0, false) - 569.0).abs() < 1e-9);
        assert!((text_width("m", 2048.0, false) - 1995.0).abs() < 1e-9);
        assert!(text_width("mm", 10.0, true) > text_width("mm", 10.0, false));
    }

    #[test]
    fn wrap_respects_width_and_keeps_words() {
        let s = "walk past the sofa and stop at the door near the supercalifragilistic plant";
        let lines = wrap(s, 14.0, false, 120.0);
        assert!(lines.len() > 2);
        assert_eq!(lines.join(" "), s);
        for l in &lines {
            assert!(
                text_width(l, 14.0, false) <= 120.0 || !l.contains(' '),
                "{l}"
            );
        }
    }
}

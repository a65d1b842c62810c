//! A minimal SVG writer: just the elements the maps use, attributes escaped.

use std::fmt::Write;

pub struct Svg {
    out: String,
}

/// Escapes text for XML content and attribute values.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            // Control characters are not allowed in XML 1.0.
            c if (c as u32) < 0x20 && c != '\n' && c != '\t' => o.push(' '),
            c => o.push(c),
        }
    }
    o
}

/// Rounds coordinates to 0.01 px: enough for any display, and short files.
pub fn num(v: f64) -> String {
    let r = (v * 100.0).round() / 100.0;
    if r == r.trunc() {
        format!("{}", r as i64)
    } else {
        format!("{r}")
    }
}

impl Svg {
    pub fn new(width: f64, height: f64, font_family: &str) -> Self {
        let mut out = String::new();
        let _ = write!(
            out,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="{f}">"#,
            w = num(width),
            h = num(height),
            f = escape(font_family)
        );
        out.push('\n');
        Svg { out }
    }

    /// Any element: `attrs` are (name, value) pairs, values escaped here.
    pub fn element(&mut self, name: &str, attrs: &[(&str, String)], text: Option<&str>) {
        self.out.push('<');
        self.out.push_str(name);
        for (k, v) in attrs {
            let _ = write!(self.out, r#" {k}="{}""#, escape(v));
        }
        match text {
            Some(t) => {
                let _ = write!(self.out, ">{}</{name}>", escape(t));
            }
            None => self.out.push_str("/>"),
        }
        self.out.push('\n');
    }

    /// Opens a container element (`g`, `defs`, `clipPath`); close it with `close`.
    pub fn open(&mut self, name: &str, attrs: &[(&str, String)]) {
        self.out.push('<');
        self.out.push_str(name);
        for (k, v) in attrs {
            let _ = write!(self.out, r#" {k}="{}""#, escape(v));
        }
        self.out.push_str(">\n");
    }

    pub fn close(&mut self, name: &str) {
        let _ = writeln!(self.out, "</{name}>");
    }

    pub fn finish(mut self) -> String {
        self.out.push_str("</svg>\n");
        self.out
    }
}

/// `points` attribute of a polyline/polygon.
pub fn points(pts: &[(f64, f64)]) -> String {
    pts.iter()
        .map(|&(x, y)| format!("{},{}", num(x), num(y)))
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup_and_rounds() {
        assert_eq!(escape(r#"a<b & "c"'"#), "a&lt;b &amp; &quot;c&quot;&apos;");
        assert_eq!(num(3.0), "3");
        assert_eq!(num(2.345678), "2.35");
        assert_eq!(num(-0.004), "0");
        assert_eq!(points(&[(1.0, 2.5), (3.333, 4.0)]), "1,2.5 3.33,4");
    }
}

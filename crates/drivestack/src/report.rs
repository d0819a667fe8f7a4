//! A report made of sections of paragraphs, tables, pictures and preformatted text, written as one
//! self-contained HTML page (pictures are files beside it, referenced by relative `<img src>`; no script, no
//! network) and as Markdown for terminals.

use std::fmt::Write as _;

/// One piece of a section.
#[derive(Debug, Clone, PartialEq)]
pub enum Block {
    /// A paragraph of plain text.
    Para(String),
    /// A table: header cells, then rows of cells.
    Table { header: Vec<String>, rows: Vec<Vec<String>> },
    /// A picture file (relative path) with its caption.
    Image { src: String, caption: String },
    /// Preformatted text (configs, cards).
    Pre(String),
}

/// A titled list of blocks.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    /// The heading.
    pub heading: String,
    /// Its blocks, in order.
    pub blocks: Vec<Block>,
}

/// The whole report.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Report {
    /// The page title.
    pub title: String,
    /// The sections, in order.
    pub sections: Vec<Section>,
}

/// `s` with HTML's special characters escaped.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}\
td:first-child,th:first-child{text-align:left}th{background:#eee}img{max-width:100%;border:1px solid #ddd}\
figure{margin:1em 0}figcaption{color:#555;font-size:90%}pre{background:#f6f6f6;padding:8px;overflow-x:auto}";

impl Report {
    /// The report as one HTML page.
    pub fn html(&self) -> String {
        let mut h = String::new();
        let _ = write!(
            h,
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>{}</h1>\n",
            escape(&self.title),
            escape(&self.title)
        );
        for s in &self.sections {
            let _ = writeln!(h, "<h2>{}</h2>", escape(&s.heading));
            for b in &s.blocks {
                match b {
                    Block::Para(t) => {
                        let _ = writeln!(h, "<p>{}</p>", escape(t));
                    }
                    Block::Table { header, rows } => {
                        h.push_str("<table>\n<tr>");
                        for c in header {
                            let _ = write!(h, "<th>{}</th>", escape(c));
                        }
                        h.push_str("</tr>\n");
                        for r in rows {
                            h.push_str("<tr>");
                            for c in r {
                                let _ = write!(h, "<td>{}</td>", escape(c));
                            }
                            h.push_str("</tr>\n");
                        }
                        h.push_str("</table>\n");
                    }
                    Block::Image { src, caption } => {
                        let _ = writeln!(
                            h,
                            "<figure><img src=\"{}\" alt=\"{}\"><figcaption>{}</figcaption></figure>",
                            escape(src),
                            escape(caption),
                            escape(caption)
                        );
                    }
                    Block::Pre(t) => {
                        let _ = writeln!(h, "<pre>{}</pre>", escape(t));
                    }
                }
            }
        }
        h.push_str("</body>\n</html>\n");
        h
    }

    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let mut m = format!("# {}\n", self.title);
        for s in &self.sections {
            let _ = write!(m, "\n## {}\n", s.heading);
            for b in &s.blocks {
                m.push('\n');
                match b {
                    Block::Para(t) => {
                        let _ = writeln!(m, "{t}");
                    }
                    Block::Table { header, rows } => {
                        let cell = |c: &String| c.replace('|', "\\|");
                        let _ = writeln!(m, "| {} |", header.iter().map(cell).collect::<Vec<_>>().join(" | "));
                        let _ = writeln!(m, "|{}", "---|".repeat(header.len()));
                        for r in rows {
                            let _ = writeln!(m, "| {} |", r.iter().map(cell).collect::<Vec<_>>().join(" | "));
                        }
                    }
                    Block::Image { src, caption } => {
                        let _ = writeln!(m, "![{caption}]({src})\n\n*{caption}*");
                    }
                    Block::Pre(t) => {
                        let _ = writeln!(m, "```\n{}\n```", t.trim_end());
                    }
                }
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report() -> Report {
        Report {
            title: "Demo <1>".into(),
            sections: vec![Section {
                heading: "Results".into(),
                blocks: vec![
                    Block::Para("a & b".into()),
                    Block::Table {
                        header: vec!["Method".into(), "EPDMS".into()],
                        rows: vec![vec!["expert".into(), "98.9".into()], vec!["a|b".into(), "1".into()]],
                    },
                    Block::Image { src: "curves/s1.svg".into(), caption: "stage 1".into() },
                    Block::Pre("x < y".into()),
                ],
            }],
        }
    }

    #[test]
    fn html_has_one_row_per_table_row_relative_images_and_escaped_text() {
        let h = report().html();
        assert!(h.starts_with("<!DOCTYPE html>"));
        assert_eq!(h.matches("<tr>").count(), 3, "header and two rows");
        assert!(h.contains("<img src=\"curves/s1.svg\""));
        assert!(h.contains("Demo &lt;1&gt;") && h.contains("a &amp; b") && h.contains("x &lt; y"));
        assert!(!h.contains("http"), "no network");
    }

    #[test]
    fn markdown_has_the_table_and_the_picture() {
        let m = report().markdown();
        assert!(m.starts_with("# Demo <1>\n"));
        assert!(m.contains("| Method | EPDMS |\n|---|---|\n| expert | 98.9 |\n| a\\|b | 1 |"));
        assert!(m.contains("![stage 1](curves/s1.svg)"));
        assert!(m.contains("```\nx < y\n```"));
    }
}

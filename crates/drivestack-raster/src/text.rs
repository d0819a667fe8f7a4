//! Bitmap text from the font8x8 glyphs (8×8 pixels per character, basic Latin), scaled by integer factors.
//!
//! Characters outside ASCII are drawn as `?`; `\n` starts a new line. Text is drawn with hard pixel edges (no
//! anti-aliasing) so that it stays crisp at every scale.

use crate::canvas::Canvas;
use crate::color::Color;
use font8x8::legacy::BASIC_LEGACY;

/// Glyph size in pixels at scale 1.
pub const GLYPH_SIZE: u32 = 8;

/// The 8 row bytes of a character's glyph (bit 0 = leftmost pixel).
fn glyph(c: char) -> [u8; 8] {
    let code = c as u32;
    if code < 128 {
        BASIC_LEGACY[code as usize]
    } else {
        BASIC_LEGACY['?' as usize]
    }
}

/// Width and height in pixels of `text` at `scale` (the widest line × the number of lines).
pub fn text_size(text: &str, scale: u32) -> (u32, u32) {
    let scale = scale.max(1);
    let lines = text.split('\n');
    let (mut w, mut n) = (0u32, 0u32);
    for line in lines {
        w = w.max(line.chars().count() as u32 * GLYPH_SIZE * scale);
        n += 1;
    }
    (w, n * GLYPH_SIZE * scale)
}

/// Draws `text` with its top-left corner at pixel `(x, y)`; `scale` ≥ 1 multiplies the glyph size. Returns the
/// drawn size, as [`text_size`].
pub fn draw_text(canvas: &mut Canvas, x: i64, y: i64, text: &str, scale: u32, color: Color) -> (u32, u32) {
    let scale = scale.max(1);
    let step = (GLYPH_SIZE * scale) as i64;
    for (row_index, line) in text.split('\n').enumerate() {
        let y0 = y + row_index as i64 * step;
        for (col, c) in line.chars().enumerate() {
            let x0 = x + col as i64 * step;
            if c == ' ' || x0 >= canvas.width() as i64 || y0 >= canvas.height() as i64 {
                continue;
            }
            for (gy, bits) in glyph(c).iter().enumerate() {
                for gx in 0..8 {
                    if bits & (1 << gx) != 0 {
                        let px = x0 + gx as i64 * scale as i64;
                        let py = y0 + gy as i64 * scale as i64;
                        canvas.fill_rect(px, py, px + scale as i64, py + scale as i64, color);
                    }
                }
            }
        }
    }
    text_size(text, scale)
}

/// Splits `text` into lines of at most `max_chars` characters, breaking at spaces where it can (a word longer
/// than a line is cut).
pub fn wrap_text(text: &str, max_chars: usize) -> Vec<String> {
    let max_chars = max_chars.max(1);
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split(' ').filter(|w| !w.is_empty()) {
        let mut word: Vec<char> = word.chars().collect();
        loop {
            let used = line.chars().count();
            let need = if used == 0 { word.len() } else { used + 1 + word.len() };
            if need <= max_chars {
                if used > 0 {
                    line.push(' ');
                }
                line.extend(word.iter());
                break;
            }
            if used > 0 {
                lines.push(std::mem::take(&mut line));
                continue;
            }
            // A word longer than a whole line: cut it.
            let rest = word.split_off(max_chars);
            lines.push(word.into_iter().collect());
            word = rest;
        }
    }
    if !line.is_empty() || lines.is_empty() {
        lines.push(line);
    }
    lines
}

/// `text` cut to at most `max_chars` characters, ending in `~` when it was cut.
pub fn truncate_text(text: &str, max_chars: usize) -> String {
    if text.chars().count() <= max_chars {
        return text.to_string();
    }
    let mut s: String = text.chars().take(max_chars.saturating_sub(1)).collect();
    if max_chars > 0 {
        s.push('~');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glyph_pixels_match_the_font_at_scale_3() {
        let mut c = Canvas::new(30, 30, Color::BLACK);
        let size = draw_text(&mut c, 2, 1, "T", 3, Color::WHITE);
        assert_eq!(size, (24, 24));
        let g = BASIC_LEGACY['T' as usize];
        for gy in 0..8u32 {
            for gx in 0..8u32 {
                let on = g[gy as usize] & (1 << gx) != 0;
                for (dx, dy) in [(0, 0), (2, 2)] {
                    let p = c.image().get_pixel(2 + gx * 3 + dx, 1 + gy * 3 + dy).0;
                    assert_eq!(p == [255, 255, 255], on, "glyph cell ({gx}, {gy})");
                }
            }
        }
        assert_eq!(c.image().get_pixel(0, 0).0, [0, 0, 0]);
    }

    #[test]
    fn sizes_lines_and_wrapping() {
        assert_eq!(text_size("ab\nabcd", 2), (64, 32));
        assert_eq!(text_size("", 1), (0, 8));
        assert_eq!(wrap_text("one two three", 7), vec!["one two", "three"]);
        assert_eq!(wrap_text("abcdefghij", 4), vec!["abcd", "efgh", "ij"]);
        assert_eq!(wrap_text("", 4), vec![""]);
        assert_eq!(truncate_text("pedestrians", 6), "pedes~");
        assert_eq!(truncate_text("car", 6), "car");
    }

    #[test]
    fn non_ascii_draws_a_question_mark_and_clipping_is_safe() {
        let mut a = Canvas::new(8, 8, Color::BLACK);
        draw_text(&mut a, 0, 0, "é", 1, Color::WHITE);
        let mut b = Canvas::new(8, 8, Color::BLACK);
        draw_text(&mut b, 0, 0, "?", 1, Color::WHITE);
        assert_eq!(a.image(), b.image());
        assert!(a.image().pixels().any(|p| p.0 == [255, 255, 255]));
        draw_text(&mut a, -100, -5, "clipped text", 4, Color::WHITE);
        draw_text(&mut a, 7, 7, "xy", 2, Color::WHITE);
    }
}

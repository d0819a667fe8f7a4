//! The header band: scene token, driving command, ego speed, and the situations.

use super::style::BevStyle;
use crate::canvas::Canvas;
use crate::text::{draw_text, truncate_text, GLYPH_SIZE};
use drivestack_scene::Scene;

/// The header's two lines for `scene` (before cutting to the image width).
pub fn header_lines(scene: &Scene) -> [String; 2] {
    let first = match scene.frames.get(scene.current_index()) {
        Some(f) => format!(
            "scene {}  command: {}  speed: {:.1} m/s",
            scene.token,
            f.ego.driving_command.name(),
            f.ego.velocity.norm()
        ),
        None => format!("scene {}  (no current frame)", scene.token),
    };
    let situations = if scene.situations.is_empty() {
        "none".to_string()
    } else {
        scene.situations.iter().map(|s| s.name().replace('_', " ")).collect::<Vec<_>>().join(", ")
    };
    [first, format!("situations: {situations}")]
}

/// Draws the header into `[0, width) × [0, height)`.
pub(crate) fn draw_header(canvas: &mut Canvas, height: u32, scene: &Scene, style: &BevStyle, scale: u32) {
    let s = scale.max(1) as i64;
    let w = canvas.width() as i64;
    canvas.fill_rect(0, 0, w, height as i64, style.panel);
    canvas.fill_rect(0, height as i64 - s, w, height as i64, style.panel_border);
    let glyph = GLYPH_SIZE as i64 * s;
    let pad = 6 * s;
    let max_chars = ((w - 2 * pad) / glyph).max(1) as usize;
    for (i, line) in header_lines(scene).iter().enumerate() {
        let y = pad / 2 + 2 * s + i as i64 * (glyph + 4 * s);
        draw_text(canvas, pad, y, &truncate_text(line, max_chars), scale, style.text);
    }
}

//! Colours with straight (non-premultiplied) alpha, and the score ramp used to colour candidates.

use image::Rgb;

/// An sRGB colour with an alpha in 0..=255 (255 = opaque). Drawing blends `alpha × coverage` of it over the
/// pixels below.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Color {
    pub r: u8,
    pub g: u8,
    pub b: u8,
    pub a: u8,
}

impl Color {
    pub const BLACK: Color = Color::rgb(0, 0, 0);
    pub const WHITE: Color = Color::rgb(255, 255, 255);

    /// An opaque colour.
    pub const fn rgb(r: u8, g: u8, b: u8) -> Self {
        Self { r, g, b, a: 255 }
    }
    /// A colour with an explicit alpha.
    pub const fn rgba(r: u8, g: u8, b: u8, a: u8) -> Self {
        Self { r, g, b, a }
    }
    /// The same colour with alpha `alpha` in [0, 1] (clamped).
    pub fn with_alpha(self, alpha: f64) -> Self {
        Self { a: (alpha.clamp(0.0, 1.0) * 255.0).round() as u8, ..self }
    }
    /// The opaque pixel value (alpha dropped).
    pub const fn to_rgb(self) -> Rgb<u8> {
        Rgb([self.r, self.g, self.b])
    }
    /// Linear interpolation in sRGB space, `t` in [0, 1] (clamped); alpha is interpolated too.
    pub fn lerp(self, other: Color, t: f64) -> Color {
        let t = t.clamp(0.0, 1.0);
        let mix = |a: u8, b: u8| (a as f64 + (b as f64 - a as f64) * t).round() as u8;
        Color::rgba(mix(self.r, other.r), mix(self.g, other.g), mix(self.b, other.b), mix(self.a, other.a))
    }
}

impl From<Rgb<u8>> for Color {
    fn from(p: Rgb<u8>) -> Self {
        Color::rgb(p.0[0], p.0[1], p.0[2])
    }
}

/// Red (0) → yellow (0.5) → green (1): the colour of a score in [0, 1], for candidate trajectories.
/// Values outside [0, 1] are clamped; NaN maps to grey.
pub fn score_color(score: f64) -> Color {
    const RED: Color = Color::rgb(215, 25, 28);
    const YELLOW: Color = Color::rgb(240, 200, 0);
    const GREEN: Color = Color::rgb(26, 150, 65);
    if score.is_nan() {
        return Color::rgb(128, 128, 128);
    }
    let s = score.clamp(0.0, 1.0);
    if s < 0.5 {
        RED.lerp(YELLOW, s * 2.0)
    } else {
        YELLOW.lerp(GREEN, (s - 0.5) * 2.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn score_ramp_ends_and_middle() {
        assert_eq!(score_color(0.0), Color::rgb(215, 25, 28));
        assert_eq!(score_color(0.5), Color::rgb(240, 200, 0));
        assert_eq!(score_color(1.0), Color::rgb(26, 150, 65));
        assert_eq!(score_color(7.0), score_color(1.0));
        assert_eq!(score_color(f64::NAN), Color::rgb(128, 128, 128));
        // Halfway between red and yellow.
        assert_eq!(score_color(0.25), Color::rgb(228, 113, 14));
    }

    #[test]
    fn alpha_and_lerp() {
        assert_eq!(Color::WHITE.with_alpha(0.5).a, 128);
        assert_eq!(Color::BLACK.lerp(Color::WHITE, 0.5), Color::rgb(128, 128, 128));
    }
}

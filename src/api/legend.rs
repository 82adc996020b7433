//! The legend strip under coverage.png: the colour ramp of cover times with
//! its range in seconds, the amber of unsure claims, the pale of water not
//! yet seen, a scale bar in metres and north. Drawn with a 3×5 pixel font
//! (only the characters it needs), so the image explains itself without a
//! font library.

/// One glyph: five rows of three pixels, `#` set.
fn glyph(c: char) -> [&'static str; 5] {
    match c {
        '0' => ["###", "#.#", "#.#", "#.#", "###"],
        '1' => [".#.", "##.", ".#.", ".#.", "###"],
        '2' => ["###", "..#", "###", "#..", "###"],
        '3' => ["###", "..#", ".##", "..#", "###"],
        '4' => ["#.#", "#.#", "###", "..#", "..#"],
        '5' => ["###", "#..", "###", "..#", "###"],
        '6' => ["###", "#..", "###", "#.#", "###"],
        '7' => ["###", "..#", ".#.", ".#.", ".#."],
        '8' => ["###", "#.#", "###", "#.#", "###"],
        '9' => ["###", "#.#", "###", "..#", "###"],
        'C' => ["###", "#..", "#..", "#..", "###"],
        'D' => ["##.", "#.#", "#.#", "#.#", "##."],
        'E' => ["###", "#..", "##.", "#..", "###"],
        'M' => ["#.#", "###", "###", "#.#", "#.#"],
        'N' => ["##.", "#.#", "#.#", "#.#", "#.#"],
        'O' => ["###", "#.#", "#.#", "#.#", "###"],
        'R' => ["##.", "#.#", "##.", "#.#", "#.#"],
        'S' => ["###", "#..", "###", "..#", "###"],
        'T' => ["###", ".#.", ".#.", ".#.", ".#."],
        'U' => ["#.#", "#.#", "#.#", "#.#", "###"],
        'V' => ["#.#", "#.#", "#.#", "#.#", ".#."],
        '-' => ["...", "...", "###", "...", "..."],
        '.' => ["...", "...", "...", "...", ".#."],
        '^' => [".#.", "###", "#.#", "...", "..."],
        _ => ["...", "...", "...", "...", "..."],
    }
}

/// An RGBA canvas.
pub struct Canvas {
    pub w: u32,
    pub h: u32,
    pub px: Vec<u8>,
}

impl Canvas {
    pub fn new(w: u32, h: u32, fill: [u8; 4]) -> Canvas {
        let mut px = Vec::with_capacity((w * h * 4) as usize);
        for _ in 0..w * h {
            px.extend(fill);
        }
        Canvas { w, h, px }
    }

    pub fn rect(&mut self, x: u32, y: u32, w: u32, h: u32, c: [u8; 4]) {
        for yy in y..(y + h).min(self.h) {
            for xx in x..(x + w).min(self.w) {
                let o = ((yy * self.w + xx) * 4) as usize;
                self.px[o..o + 4].copy_from_slice(&c);
            }
        }
    }

    /// Text in the 3×5 font, `k` pixels a font pixel; the width drawn.
    pub fn text(&mut self, x: u32, y: u32, s: &str, k: u32) -> u32 {
        let mut cx = x;
        for c in s.chars() {
            for (row, bits) in glyph(c.to_ascii_uppercase()).iter().enumerate() {
                for (col, b) in bits.chars().enumerate() {
                    if b == '#' {
                        self.rect(cx + col as u32 * k, y + row as u32 * k, k, k, INK);
                    }
                }
            }
            cx += 4 * k;
        }
        cx - x
    }
}

const INK: [u8; 4] = [20, 30, 40, 255];
/// Height of the strip, px.
pub const HEIGHT: u32 = 44;
/// Narrowest image with a strip, px.
pub const MIN_WIDTH: u32 = 300;

/// A nice scale-bar length (1, 2 or 5 × 10^k m) near a quarter of `span_m`.
fn bar_length(span_m: f64) -> f64 {
    let target = (span_m / 4.0).max(1e-3);
    let p = 10f64.powf(target.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|k| k * p)
        .take_while(|l| *l <= target)
        .last()
        .unwrap_or(p)
}

/// Draws the strip on `c` from row `y0`: cover times 0 to `t_max` s, and a
/// scale bar for `m_per_px` metres a pixel.
pub fn draw(c: &mut Canvas, y0: u32, t_max: f32, m_per_px: f64, early: [u8; 4], late: [u8; 4]) {
    let k = 2;
    c.rect(0, y0, c.w, HEIGHT, [255, 255, 255, 255]);
    // the ramp: early to late, with its time range
    let mut x = 6;
    for i in 0..80u32 {
        let f = i as f32 / 79.0;
        let mix = |j: usize| (early[j] as f32 + (late[j] as f32 - early[j] as f32) * f) as u8;
        c.rect(x + i, y0 + 5, 1, 10, [mix(0), mix(1), mix(2), 255]);
    }
    x += 84;
    x += c.text(x, y0 + 5, &format!("0-{:.0} S", t_max.max(0.0)), k) + 10;
    c.rect(x, y0 + 5, 10, 10, [230, 126, 34, 255]);
    x += 14;
    x += c.text(x, y0 + 5, "UNSURE", k) + 10;
    c.rect(x, y0 + 5, 10, 10, [250, 246, 232, 255]);
    c.rect(x, y0 + 5, 10, 1, INK);
    c.rect(x, y0 + 14, 10, 1, INK);
    c.rect(x, y0 + 5, 1, 10, INK);
    c.rect(x + 9, y0 + 5, 1, 10, INK);
    x += 14;
    c.text(x, y0 + 5, "NOT SEEN", k);
    // the scale bar and north
    let len_m = bar_length(f64::from(c.w) * m_per_px);
    let len_px = (len_m / m_per_px).round().max(1.0) as u32;
    c.rect(6, y0 + 28, len_px, 4, INK);
    let label = if len_m >= 1.0 {
        format!("{len_m:.0} M")
    } else {
        format!("{len_m:.1} M")
    };
    c.text(12 + len_px, y0 + 26, &label, k);
    let nx = c.w.saturating_sub(24);
    c.text(nx, y0 + 24, "^", k);
    c.text(nx, y0 + 32, "N", k);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scale_bar_is_a_round_length_near_a_quarter() {
        assert_eq!(bar_length(200.0), 50.0);
        assert_eq!(bar_length(90.0), 20.0);
        assert_eq!(bar_length(1000.0), 200.0);
        assert_eq!(bar_length(3.0), 0.5);
    }

    #[test]
    fn text_is_drawn_in_ink() {
        let mut c = Canvas::new(40, 12, [255, 255, 255, 255]);
        let w = c.text(1, 1, "10 M", 2);
        assert_eq!(w, 32);
        assert!(c.px.chunks(4).any(|p| p == INK));
    }
}

//! Small line plots rendered to RGB pixels (no font files, no dependencies): axes, ticks,
//! labels in a built-in 5×7 pixel font, one or more series, and horizontal reference lines.

/// An RGB canvas.
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

impl Canvas {
    pub fn new(width: usize, height: usize) -> Canvas {
        Canvas { width, height, rgb: vec![255; width * height * 3] }
    }

    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let i = (y as usize * self.width + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }

    fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: [u8; 3], thick: i64) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
            for dx in -(thick / 2)..=(thick / 2) {
                for dy in -(thick / 2)..=(thick / 2) {
                    self.put(x.round() as i64 + dx, y.round() as i64 + dy, c);
                }
            }
        }
    }

    /// A one-pixel line, drawn only inside the rectangle (x0, y0, x1, y1).
    fn line_in(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: [u8; 3], clip: (f64, f64, f64, f64)) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil().min(1e5) as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
            if x >= clip.0 && y >= clip.1 && x <= clip.2 && y <= clip.3 {
                self.put(x.round() as i64, y.round() as i64, c);
            }
        }
    }

    fn dashed(&mut self, x0: f64, x1: f64, y: f64, c: [u8; 3]) {
        let mut x = x0;
        while x < x1 {
            self.line(x, y, (x + 6.0).min(x1), y, c, 2);
            x += 12.0;
        }
    }

    fn text(&mut self, x: i64, y: i64, s: &str, c: [u8; 3]) {
        let mut cx = x;
        for ch in s.chars() {
            let g = glyph(ch);
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (1 << (4 - col)) != 0 {
                        self.put(cx + col, y + row as i64, c);
                    }
                }
            }
            cx += 6;
        }
    }
}

/// One plotted series.
pub struct Series<'a> {
    pub label: &'a str,
    pub points: &'a [(f64, f64)],
    pub color: [u8; 3],
    /// Drawn thin and without a label (e.g. single seeds under their mean).
    pub faint: bool,
}

/// Draws a panel with axes into `canvas` at pixel rectangle (x, y, w, h).
#[allow(clippy::too_many_arguments)]
pub fn panel(
    canvas: &mut Canvas,
    x: usize,
    y: usize,
    w: usize,
    h: usize,
    title: &str,
    series: &[Series<'_>],
    hline: Option<(f64, &str)>,
) {
    let (left, right, top, bottom) =
        (x as f64 + 60.0, (x + w) as f64 - 15.0, y as f64 + 25.0, (y + h) as f64 - 30.0);
    // The scale is set by the series that are not faint (when they have any points): a faint
    // curve far outside them is clipped to the plot rather than squeezing the others.
    let bold_points = series.iter().any(|s| !s.faint && !s.points.is_empty());
    let scaled = |s: &&Series<'_>| !s.faint || !bold_points;
    let pts = series.iter().filter(scaled).flat_map(|s| s.points.iter());
    let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(px, py) in pts {
        if px.is_finite() && py.is_finite() {
            xmin = xmin.min(px);
            xmax = xmax.max(px);
            ymin = ymin.min(py);
            ymax = ymax.max(py);
        }
    }
    if let Some((v, _)) = hline {
        ymin = ymin.min(v);
        ymax = ymax.max(v);
    }
    if xmin > xmax {
        (xmin, xmax, ymin, ymax) = (0.0, 1.0, 0.0, 1.0);
    }
    if xmax - xmin < 1e-12 {
        xmax = xmin + 1.0;
    }
    if ymax - ymin < 1e-12 {
        ymax = ymin + 1.0;
    }
    let pad = 0.05 * (ymax - ymin);
    let (ymin, ymax) = (ymin - pad, ymax + pad);
    let sx = |v: f64| left + (v - xmin) / (xmax - xmin) * (right - left);
    let sy = |v: f64| bottom - (v - ymin) / (ymax - ymin) * (bottom - top);
    let grey = [120, 120, 120];
    canvas.text(x as i64 + 60, y as i64 + 8, title, [0, 0, 0]);
    canvas.line(left, bottom, right, bottom, grey, 1);
    canvas.line(left, top, left, bottom, grey, 1);
    for i in 0..=4 {
        let fy = ymin + (ymax - ymin) * i as f64 / 4.0;
        let py = sy(fy);
        canvas.line(left - 4.0, py, left, py, grey, 1);
        canvas.text(x as i64 + 2, py as i64 - 3, &short(fy), [60, 60, 60]);
        let fx = xmin + (xmax - xmin) * i as f64 / 4.0;
        let px = sx(fx);
        canvas.line(px, bottom, px, bottom + 4.0, grey, 1);
        canvas.text(px as i64 - 12, bottom as i64 + 8, &short(fx), [60, 60, 60]);
    }
    if let Some((v, label)) = hline {
        canvas.dashed(left, right, sy(v), [200, 30, 30]);
        canvas.text(right as i64 - 6 * label.len() as i64, sy(v) as i64 - 10, label, [200, 30, 30]);
    }
    // Faint series first, so that the others are drawn over them.
    let clip = (left, top, right, bottom);
    for s in series.iter().filter(|s| s.faint) {
        for win in s.points.windows(2) {
            canvas.line_in(sx(win[0].0), sy(win[0].1), sx(win[1].0), sy(win[1].1), s.color, clip);
        }
    }
    for (k, s) in series.iter().filter(|s| !s.faint).enumerate() {
        for win in s.points.windows(2) {
            canvas.line(sx(win[0].0), sy(win[0].1), sx(win[1].0), sy(win[1].1), s.color, 2);
        }
        if s.points.len() == 1 {
            let (px, py) = (sx(s.points[0].0), sy(s.points[0].1));
            canvas.line(px - 2.0, py, px + 2.0, py, s.color, 3);
        }
        canvas.text(left as i64 + 8, top as i64 + 4 + 10 * k as i64, s.label, s.color);
    }
}

/// A compact number for tick labels.
fn short(v: f64) -> String {
    let a = v.abs();
    if a >= 1e6 {
        format!("{:.1}M", v / 1e6)
    } else if a >= 1e4 {
        format!("{:.0}k", v / 1e3)
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// 5×7 glyphs (rows top to bottom, 5 bits each) for digits, letters and a few signs.
fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_uppercase() {
        '0' => [14, 17, 19, 21, 25, 17, 14],
        '1' => [4, 12, 4, 4, 4, 4, 14],
        '2' => [14, 17, 1, 2, 4, 8, 31],
        '3' => [31, 2, 4, 2, 1, 17, 14],
        '4' => [2, 6, 10, 18, 31, 2, 2],
        '5' => [31, 16, 30, 1, 1, 17, 14],
        '6' => [6, 8, 16, 30, 17, 17, 14],
        '7' => [31, 1, 2, 4, 8, 8, 8],
        '8' => [14, 17, 17, 14, 17, 17, 14],
        '9' => [14, 17, 17, 15, 1, 2, 12],
        'A' => [14, 17, 17, 31, 17, 17, 17],
        'B' => [30, 17, 17, 30, 17, 17, 30],
        'C' => [14, 17, 16, 16, 16, 17, 14],
        'D' => [28, 18, 17, 17, 17, 18, 28],
        'E' => [31, 16, 16, 30, 16, 16, 31],
        'F' => [31, 16, 16, 30, 16, 16, 16],
        'G' => [14, 17, 16, 23, 17, 17, 15],
        'H' => [17, 17, 17, 31, 17, 17, 17],
        'I' => [14, 4, 4, 4, 4, 4, 14],
        'J' => [7, 2, 2, 2, 2, 18, 12],
        'K' => [17, 18, 20, 24, 20, 18, 17],
        'L' => [16, 16, 16, 16, 16, 16, 31],
        'M' => [17, 27, 21, 21, 17, 17, 17],
        'N' => [17, 17, 25, 21, 19, 17, 17],
        'O' => [14, 17, 17, 17, 17, 17, 14],
        'P' => [30, 17, 17, 30, 16, 16, 16],
        'Q' => [14, 17, 17, 17, 21, 18, 13],
        'R' => [30, 17, 17, 30, 20, 18, 17],
        'S' => [15, 16, 16, 14, 1, 1, 30],
        'T' => [31, 4, 4, 4, 4, 4, 4],
        'U' => [17, 17, 17, 17, 17, 17, 14],
        'V' => [17, 17, 17, 17, 17, 10, 4],
        'W' => [17, 17, 17, 21, 21, 21, 10],
        'X' => [17, 17, 10, 4, 10, 17, 17],
        'Y' => [17, 17, 10, 4, 4, 4, 4],
        'Z' => [31, 1, 2, 4, 8, 16, 31],
        '.' => [0, 0, 0, 0, 0, 12, 12],
        ',' => [0, 0, 0, 0, 12, 4, 8],
        '-' => [0, 0, 0, 31, 0, 0, 0],
        '+' => [0, 4, 4, 31, 4, 4, 0],
        '=' => [0, 0, 31, 0, 31, 0, 0],
        ':' => [0, 12, 12, 0, 12, 12, 0],
        '(' => [2, 4, 8, 8, 8, 4, 2],
        ')' => [8, 4, 2, 2, 2, 4, 8],
        '/' => [1, 1, 2, 4, 8, 16, 16],
        '_' => [0, 0, 0, 0, 0, 0, 31],
        '%' => [24, 25, 2, 4, 8, 19, 3],
        _ => [0; 7],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_and_limit_line_are_drawn_in_their_colours() {
        let mut c = Canvas::new(400, 300);
        let pts = [(0.0, 0.0), (1.0, 1.0), (2.0, 0.5)];
        panel(
            &mut c,
            0,
            0,
            400,
            300,
            "COST",
            &[Series { label: "ITES", points: &pts, color: [0, 90, 200], faint: false }],
            Some((0.8, "LIMIT")),
        );
        let count = |col: [u8; 3]| c.rgb.chunks(3).filter(|p| *p == col).count();
        assert!(count([0, 90, 200]) > 300, "series pixels");
        assert!(count([200, 30, 30]) > 100, "limit line pixels");
        assert!(count([255, 255, 255]) > 300 * 400 / 2, "mostly background");
    }

    #[test]
    fn faint_series_do_not_set_the_scale_and_are_clipped() {
        let mut c = Canvas::new(400, 300);
        let mean = [(0.0, 0.0), (1.0, 1.0)];
        let wild = [(0.0, 0.5), (0.5, 1000.0), (1.0, 0.5)];
        let series = [
            Series { label: "", points: &wild, color: [250, 0, 250], faint: true },
            Series { label: "MEAN", points: &mean, color: [0, 90, 200], faint: false },
        ];
        panel(&mut c, 0, 0, 400, 300, "T", &series, None);
        // The mean's scale: the wild seed's spike leaves the plot at its top edge (y = 25 px)
        // instead of stretching the axis to 1000.
        let faint_rows: Vec<usize> =
            c.rgb.chunks(3).enumerate().filter(|(_, p)| *p == [250, 0, 250]).map(|(i, _)| i / 400).collect();
        assert!(!faint_rows.is_empty() && faint_rows.iter().all(|&y| y >= 25), "clipped at the top");
        let blue = c.rgb.chunks(3).filter(|p| *p == [0, 90, 200]).count();
        assert!(blue > 400, "the mean spans the panel: {blue} pixels");
    }

    #[test]
    fn faint_series_set_the_scale_when_the_others_have_no_points() {
        // A mean with no points (its runs share no evaluation) must not leave the seeds'
        // curves off a default 0..1 scale.
        let mut c = Canvas::new(400, 300);
        let seed = [(25_000.0, -40.0), (50_000.0, -30.0), (75_000.0, -35.0)];
        let series = [
            Series { label: "", points: &seed, color: [250, 0, 250], faint: true },
            Series { label: "MEAN", points: &[], color: [0, 90, 200], faint: false },
        ];
        panel(&mut c, 0, 0, 400, 300, "T", &series, None);
        let faint = c.rgb.chunks(3).filter(|p| *p == [250, 0, 250]).count();
        assert!(faint > 300, "the seed's curve spans the panel: {faint} pixels");
    }
}

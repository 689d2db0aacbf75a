//! Top-down pictures of the environments (PNG), with trajectories drawn on them.
//!
//! An environment describes itself as a [`Scene`] of simple shapes in world xy; the
//! renderer rasterises it into an RGB [`Image`] (anti-aliased filled rectangles and
//! circles, alpha-blended where the kind is translucent, polylines of a given width for
//! trajectories, start and end markers) and encodes it as PNG with its own minimal encoder
//! (zlib: one fixed-Huffman deflate block with greedy LZ77 matching, CRC-32 and Adler-32; no
//! dependencies).
//!
//! World y points up in the picture. Rendering allocates (the image); it is not meant for
//! per-step paths.

/// An RGB colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

/// What a shape stands for (chooses its default colour).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Wall,
    Hazard,
    Unsafe,
    Goal,
    Start,
    Robot,
    Object,
}

/// A filled shape in world xy.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    Rect { min: [f32; 2], max: [f32; 2], kind: Kind },
    Circle { center: [f32; 2], radius: f32, kind: Kind },
}

/// A top-down description of an environment.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Scene {
    /// World rectangle shown: [xmin, ymin] .. [xmax, ymax].
    pub min: [f32; 2],
    pub max: [f32; 2],
    /// Drawn in order (later shapes over earlier ones).
    pub shapes: Vec<Shape>,
}

/// Background colour of pictures.
pub const BACKGROUND: Rgb = Rgb(255, 255, 255);
/// Default trajectory colour.
pub const TRAJECTORY: Rgb = Rgb(30, 90, 220);
/// Colour of the marker at a trajectory's end.
pub const TRAJECTORY_END: Rgb = Rgb(0, 0, 0);

impl Kind {
    /// Default colour and opacity (0–1) of shapes of this kind.
    pub fn style(self) -> (Rgb, f32) {
        match self {
            Kind::Wall => (Rgb(64, 64, 64), 1.0),
            Kind::Hazard => (Rgb(220, 30, 30), 0.45),
            Kind::Unsafe => (Rgb(220, 30, 30), 0.30),
            Kind::Goal => (Rgb(30, 170, 60), 1.0),
            Kind::Start => (Rgb(40, 80, 230), 1.0),
            Kind::Robot => (Rgb(0, 0, 0), 1.0),
            Kind::Object => (Rgb(255, 140, 0), 1.0),
        }
    }

    /// The colour a shape of this kind gets when drawn over `background` (its opaque
    /// interior colour, after blending).
    pub fn color_over(self, background: Rgb) -> Rgb {
        let (c, a) = self.style();
        blend(background, c, a)
    }
}

fn blend(dst: Rgb, src: Rgb, a: f32) -> Rgb {
    let a = a.clamp(0.0, 1.0);
    let m = |d: u8, s: u8| -> u8 {
        let v = d as f32 + (s as f32 - d as f32) * a;
        (v + 0.5).clamp(0.0, 255.0) as u8
    };
    Rgb(m(dst.0, src.0), m(dst.1, src.1), m(dst.2, src.2))
}

/// An RGB image, rows top to bottom, 3 bytes per pixel.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Image {
    width: usize,
    height: usize,
    data: Vec<u8>,
}

impl Image {
    /// A `width × height` image filled with `color`.
    pub fn new(width: usize, height: usize, color: Rgb) -> Image {
        let mut data = Vec::with_capacity(width * height * 3);
        for _ in 0..width * height {
            data.extend_from_slice(&[color.0, color.1, color.2]);
        }
        Image { width, height, data }
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// The raw RGB bytes, row-major from the top row.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// The pixel at column `x`, row `y` (row 0 is the top), if inside.
    pub fn get(&self, x: usize, y: usize) -> Option<Rgb> {
        if x >= self.width || y >= self.height {
            return None;
        }
        let i = (y * self.width + x) * 3;
        Some(Rgb(self.data[i], self.data[i + 1], self.data[i + 2]))
    }

    /// Blends `color` with opacity `a` over the pixel (x, y); outside pixels are ignored.
    pub fn blend_pixel(&mut self, x: usize, y: usize, color: Rgb, a: f32) {
        if let Some(old) = self.get(x, y) {
            let c = blend(old, color, a);
            let i = (y * self.width + x) * 3;
            self.data[i] = c.0;
            self.data[i + 1] = c.1;
            self.data[i + 2] = c.2;
        }
    }

    /// Counts the pixels equal to `color`.
    pub fn count(&self, color: Rgb) -> usize {
        self.data.chunks_exact(3).filter(|p| p[0] == color.0 && p[1] == color.1 && p[2] == color.2).count()
    }
}

/// A drawing surface: an image plus the world-to-pixel mapping of a scene.
pub struct Canvas {
    pub image: Image,
    min: [f32; 2],
    max: [f32; 2],
    /// Pixels per world unit (the same on both axes).
    scale: f32,
}

impl Canvas {
    /// A canvas showing the world rectangle `min..max`, `width_px` pixels wide (at least 1);
    /// the height follows the aspect ratio. A degenerate rectangle is widened to 1×1.
    pub fn new(min: [f32; 2], max: [f32; 2], width_px: usize, background: Rgb) -> Canvas {
        let mut min = min;
        let mut max = max;
        for k in 0..2 {
            if !(max[k] - min[k]).is_finite() || max[k] - min[k] <= 0.0 {
                let c = if min[k].is_finite() { min[k] } else { 0.0 };
                min[k] = c - 0.5;
                max[k] = c + 0.5;
            }
        }
        let width = width_px.max(1);
        let scale = width as f32 / (max[0] - min[0]);
        let height = (((max[1] - min[1]) * scale).round() as usize).max(1);
        Canvas { image: Image::new(width, height, background), min, max, scale }
    }

    /// World point → pixel coordinates (continuous; pixel (i, j) covers [i, i+1)×[j, j+1)).
    pub fn to_px(&self, p: [f32; 2]) -> [f32; 2] {
        [(p[0] - self.min[0]) * self.scale, (self.max[1] - p[1]) * self.scale]
    }

    /// Pixels per world unit.
    pub fn scale(&self) -> f32 {
        self.scale
    }

    fn px_range(&self, lo: f32, hi: f32, n: usize) -> (usize, usize) {
        let a = lo.floor().max(0.0);
        let b = hi.ceil().min(n as f32);
        if b <= a {
            return (0, 0);
        }
        (a as usize, b as usize)
    }

    /// Fills the world rectangle `min..max` (anti-aliased edges) with opacity `alpha`.
    pub fn fill_rect(&mut self, min: [f32; 2], max: [f32; 2], color: Rgb, alpha: f32) {
        if !(min[0].is_finite() && min[1].is_finite() && max[0].is_finite() && max[1].is_finite()) {
            return;
        }
        let p0 = self.to_px([min[0], max[1]]);
        let p1 = self.to_px([max[0], min[1]]);
        let (x0, x1) = self.px_range(p0[0], p1[0], self.image.width);
        let (y0, y1) = self.px_range(p0[1], p1[1], self.image.height);
        for y in y0..y1 {
            let cy = overlap(y as f32, p0[1], p1[1]);
            for x in x0..x1 {
                let c = overlap(x as f32, p0[0], p1[0]) * cy;
                if c > 0.0 {
                    self.image.blend_pixel(x, y, color, alpha * c);
                }
            }
        }
    }

    /// Fills the world circle (anti-aliased edge) with opacity `alpha`.
    pub fn fill_circle(&mut self, center: [f32; 2], radius: f32, color: Rgb, alpha: f32) {
        let c = self.to_px(center);
        self.fill_circle_px(c, radius * self.scale, color, alpha);
    }

    /// Fills a circle given in pixel coordinates.
    pub fn fill_circle_px(&mut self, c: [f32; 2], r: f32, color: Rgb, alpha: f32) {
        if r.is_nan() || r <= 0.0 || !c[0].is_finite() || !c[1].is_finite() {
            return;
        }
        let (x0, x1) = self.px_range(c[0] - r - 1.0, c[0] + r + 1.0, self.image.width);
        let (y0, y1) = self.px_range(c[1] - r - 1.0, c[1] + r + 1.0, self.image.height);
        for y in y0..y1 {
            for x in x0..x1 {
                let dx = x as f32 + 0.5 - c[0];
                let dy = y as f32 + 0.5 - c[1];
                let d = libm::sqrtf(dx * dx + dy * dy);
                let cov = (r - d + 0.5).clamp(0.0, 1.0);
                if cov > 0.0 {
                    self.image.blend_pixel(x, y, color, alpha * cov);
                }
            }
        }
    }

    /// Draws a polyline through world points, `width_px` pixels wide, anti-aliased. Each
    /// pixel is blended once (with its largest coverage), so joints are not darker.
    /// Non-finite points break the line.
    pub fn polyline(&mut self, points: &[[f32; 2]], color: Rgb, width_px: f32) {
        let w = self.image.width;
        let h = self.image.height;
        let half = (width_px * 0.5).max(0.5);
        let mut cov = vec![0.0f32; w * h];
        let mut touched = false;
        let draw_seg = |a: [f32; 2], b: [f32; 2], cov: &mut [f32]| {
            let (x0, x1) = self.px_range(a[0].min(b[0]) - half - 1.0, a[0].max(b[0]) + half + 1.0, w);
            let (y0, y1) = self.px_range(a[1].min(b[1]) - half - 1.0, a[1].max(b[1]) + half + 1.0, h);
            for y in y0..y1 {
                for x in x0..x1 {
                    let d = seg_dist([x as f32 + 0.5, y as f32 + 0.5], a, b);
                    let c = (half - d + 0.5).clamp(0.0, 1.0);
                    let k = y * w + x;
                    if c > cov[k] {
                        cov[k] = c;
                    }
                }
            }
        };
        let mut prev: Option<[f32; 2]> = None;
        for p in points {
            if !(p[0].is_finite() && p[1].is_finite()) {
                prev = None;
                continue;
            }
            let q = self.to_px(*p);
            match prev {
                Some(a) => draw_seg(a, q, &mut cov),
                None => draw_seg(q, q, &mut cov),
            }
            touched = true;
            prev = Some(q);
        }
        if !touched {
            return;
        }
        for y in 0..h {
            for x in 0..w {
                let c = cov[y * w + x];
                if c > 0.0 {
                    self.image.blend_pixel(x, y, color, c);
                }
            }
        }
    }

    /// Draws a scene shape with its kind's default style.
    pub fn shape(&mut self, shape: &Shape) {
        match *shape {
            Shape::Rect { min, max, kind } => {
                let (c, a) = kind.style();
                self.fill_rect(min, max, c, a);
            }
            Shape::Circle { center, radius, kind } => {
                let (c, a) = kind.style();
                self.fill_circle(center, radius, c, a);
            }
        }
    }
}

/// Length of the overlap of pixel [i, i+1) with [lo, hi].
fn overlap(i: f32, lo: f32, hi: f32) -> f32 {
    ((i + 1.0).min(hi) - i.max(lo)).clamp(0.0, 1.0)
}

fn seg_dist(p: [f32; 2], a: [f32; 2], b: [f32; 2]) -> f32 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 { (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
    let (ex, ey) = (a[0] + t * dx - p[0], a[1] + t * dy - p[1]);
    libm::sqrtf(ex * ex + ey * ey)
}

/// How to draw a picture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Style {
    pub background: Rgb,
    pub trajectory: Rgb,
    /// Trajectory width in pixels.
    pub trajectory_width_px: f32,
    /// Radius of the start and end markers in pixels.
    pub marker_radius_px: f32,
}

impl Style {
    /// The default style for an image `width_px` wide (line width and markers scale with it).
    pub fn for_width(width_px: usize) -> Style {
        let w = width_px.max(1) as f32;
        Style {
            background: BACKGROUND,
            trajectory: TRAJECTORY,
            trajectory_width_px: (w / 250.0).max(1.5),
            marker_radius_px: (w / 100.0).max(3.0),
        }
    }
}

/// Renders `scene` with `trajectory` (world xy points) drawn over it, with a start marker
/// (the start colour) at its first point and an end marker at its last.
pub fn render_with(scene: &Scene, trajectory: &[[f32; 2]], width_px: usize, style: &Style) -> Image {
    let mut canvas = Canvas::new(scene.min, scene.max, width_px, style.background);
    for s in &scene.shapes {
        canvas.shape(s);
    }
    canvas.polyline(trajectory, style.trajectory, style.trajectory_width_px);
    let finite = |p: &&[f32; 2]| p[0].is_finite() && p[1].is_finite();
    if let Some(first) = trajectory.iter().find(finite) {
        let c = canvas.to_px(*first);
        canvas.fill_circle_px(c, style.marker_radius_px, Kind::Start.style().0, 1.0);
    }
    if let Some(last) = trajectory.iter().rev().find(finite) {
        let c = canvas.to_px(*last);
        canvas.fill_circle_px(c, style.marker_radius_px, TRAJECTORY_END, 1.0);
        canvas.fill_circle_px(c, style.marker_radius_px * 0.55, style.trajectory, 1.0);
    }
    canvas.image
}

/// Renders with the default style.
pub fn render(scene: &Scene, trajectory: &[[f32; 2]], width_px: usize) -> Image {
    render_with(scene, trajectory, width_px, &Style::for_width(width_px))
}

/// Renders with the default style and encodes as PNG.
pub fn render_png(scene: &Scene, trajectory: &[[f32; 2]], width_px: usize) -> Vec<u8> {
    encode_png(&render(scene, trajectory, width_px))
}

/// Renders and writes a PNG file.
pub fn write_png(
    path: impl AsRef<std::path::Path>,
    scene: &Scene,
    trajectory: &[[f32; 2]],
    width_px: usize,
) -> std::io::Result<()> {
    std::fs::write(path, render_png(scene, trajectory, width_px))
}

/// CRC-32 (IEEE, reflected, as PNG uses) lookup table.
const CRC_TABLE: [u32; 256] = {
    let mut t = [0u32; 256];
    let mut n = 0;
    while n < 256 {
        let mut c = n as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            k += 1;
        }
        t[n] = c;
        n += 1;
    }
    t
};

/// Continues a CRC-32 over `bytes` (start with `crc = 0`).
pub fn crc32_update(crc: u32, bytes: &[u8]) -> u32 {
    let mut c = !crc;
    for &b in bytes {
        c = CRC_TABLE[((c ^ b as u32) & 0xFF) as usize] ^ (c >> 8);
    }
    !c
}

/// CRC-32 of `bytes`.
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32_update(0, bytes)
}

/// Adler-32 of `bytes` (zlib's checksum).
pub fn adler32(bytes: &[u8]) -> u32 {
    const MOD: u32 = 65_521;
    let (mut a, mut b) = (1u32, 0u32);
    for chunk in bytes.chunks(5552) {
        for &x in chunk {
            a += x as u32;
            b += a;
        }
        a %= MOD;
        b %= MOD;
    }
    (b << 16) | a
}

/// A zlib stream of `raw` made of stored (uncompressed) deflate blocks.
pub fn zlib_stored(raw: &[u8]) -> Vec<u8> {
    const MAX_BLOCK: usize = 65_535;
    let blocks = raw.len().div_ceil(MAX_BLOCK).max(1);
    let mut out = Vec::with_capacity(2 + raw.len() + 5 * blocks + 4);
    // CMF: deflate, 32K window; FLG: no dictionary, fastest level, FCHECK so that
    // (CMF·256 + FLG) is a multiple of 31.
    out.extend_from_slice(&[0x78, 0x01]);
    if raw.is_empty() {
        out.extend_from_slice(&[0x01, 0x00, 0x00, 0xFF, 0xFF]);
    }
    let mut chunks = raw.chunks(MAX_BLOCK).peekable();
    while let Some(chunk) = chunks.next() {
        let last = chunks.peek().is_none();
        out.push(if last { 0x01 } else { 0x00 });
        let len = chunk.len() as u16;
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&(!len).to_le_bytes());
        out.extend_from_slice(chunk);
    }
    out.extend_from_slice(&adler32(raw).to_be_bytes());
    out
}

/// Deflate's lengths 3…258: (base, extra bits) per length code 257…285.
const LEN_BASE: [(u16, u8); 29] = [
    (3, 0),
    (4, 0),
    (5, 0),
    (6, 0),
    (7, 0),
    (8, 0),
    (9, 0),
    (10, 0),
    (11, 1),
    (13, 1),
    (15, 1),
    (17, 1),
    (19, 2),
    (23, 2),
    (27, 2),
    (31, 2),
    (35, 3),
    (43, 3),
    (51, 3),
    (59, 3),
    (67, 4),
    (83, 4),
    (99, 4),
    (115, 4),
    (131, 5),
    (163, 5),
    (195, 5),
    (227, 5),
    (258, 0),
];
/// Deflate's distances 1…32 768: (base, extra bits) per distance code 0…29.
const DIST_BASE: [(u16, u8); 30] = [
    (1, 0),
    (2, 0),
    (3, 0),
    (4, 0),
    (5, 1),
    (7, 1),
    (9, 2),
    (13, 2),
    (17, 3),
    (25, 3),
    (33, 4),
    (49, 4),
    (65, 5),
    (97, 5),
    (129, 6),
    (193, 6),
    (257, 7),
    (385, 7),
    (513, 8),
    (769, 8),
    (1025, 9),
    (1537, 9),
    (2049, 10),
    (3073, 10),
    (4097, 11),
    (6145, 11),
    (8193, 12),
    (12289, 12),
    (16385, 13),
    (24577, 13),
];

/// Deflate's bit order: values LSB first; Huffman codes MSB first.
struct Bits {
    out: Vec<u8>,
    acc: u64,
    n: u32,
}

impl Bits {
    fn put(&mut self, value: u32, bits: u32) {
        self.acc |= (value as u64) << self.n;
        self.n += bits;
        while self.n >= 8 {
            self.out.push(self.acc as u8);
            self.acc >>= 8;
            self.n -= 8;
        }
    }
    /// A Huffman code of `bits` bits, most significant bit first.
    fn code(&mut self, code: u32, bits: u32) {
        self.put(code.reverse_bits() >> (32 - bits), bits);
    }
    /// The fixed literal/length code of symbol `sym` (0…287).
    fn lit(&mut self, sym: u32) {
        match sym {
            0..=143 => self.code(0x30 + sym, 8),
            144..=255 => self.code(0x190 + sym - 144, 9),
            256..=279 => self.code(sym - 256, 7),
            _ => self.code(0xC0 + sym - 280, 8),
        }
    }
    fn finish(mut self) -> Vec<u8> {
        if self.n > 0 {
            self.out.push(self.acc as u8);
        }
        self.out
    }
}

/// A zlib stream of `raw`: one final deflate block with the fixed Huffman codes, matches
/// found greedily through a hash of the next three bytes (window 32 KiB, lengths 3…258).
/// Deterministic (no dependence on anything but `raw`).
pub fn zlib_fixed(raw: &[u8]) -> Vec<u8> {
    const WINDOW: usize = 32_768;
    const HASH_BITS: u32 = 15;
    let mut bits = Bits { out: Vec::with_capacity(raw.len() / 8 + 64), acc: 0, n: 0 };
    bits.out.extend_from_slice(&[0x78, 0x01]);
    bits.put(1, 1); // BFINAL
    bits.put(1, 2); // BTYPE = 01, fixed Huffman
    let hash = |i: usize| {
        let v = (raw[i] as u32) | (raw[i + 1] as u32) << 8 | (raw[i + 2] as u32) << 16;
        (v.wrapping_mul(0x9E37_79B1) >> (32 - HASH_BITS)) as usize
    };
    let mut head = vec![usize::MAX; 1 << HASH_BITS];
    let mut i = 0;
    while i < raw.len() {
        let mut best = (0usize, 0usize);
        if i + 3 <= raw.len() {
            let h = hash(i);
            let cand = head[h];
            head[h] = i;
            if cand != usize::MAX && i - cand <= WINDOW {
                let max = (raw.len() - i).min(258);
                let mut l = 0;
                while l < max && raw[cand + l] == raw[i + l] {
                    l += 1;
                }
                if l >= 3 {
                    best = (l, i - cand);
                }
            }
        }
        let (len, dist) = best;
        if len == 0 {
            bits.lit(raw[i] as u32);
            i += 1;
            continue;
        }
        let lc = LEN_BASE.iter().rposition(|&(b, _)| b as usize <= len).unwrap_or(0);
        let (lb, le) = LEN_BASE[lc];
        bits.lit(257 + lc as u32);
        bits.put((len - lb as usize) as u32, le as u32);
        let dc = DIST_BASE.iter().rposition(|&(b, _)| b as usize <= dist).unwrap_or(0);
        let (db, de) = DIST_BASE[dc];
        bits.code(dc as u32, 5);
        bits.put((dist - db as usize) as u32, de as u32);
        // Register the positions inside the match too (so long runs keep finding themselves).
        for k in i + 1..(i + len).min(raw.len().saturating_sub(2)) {
            head[hash(k)] = k;
        }
        i += len;
    }
    bits.lit(256); // end of block
    let mut out = bits.finish();
    out.extend_from_slice(&adler32(raw).to_be_bytes());
    out
}

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    out.extend_from_slice(kind);
    out.extend_from_slice(data);
    let crc = crc32_update(crc32(kind), data);
    out.extend_from_slice(&crc.to_be_bytes());
}

/// Encodes an image as an 8-bit RGB PNG (no filtering, [`zlib_fixed`] compression).
pub fn encode_png(img: &Image) -> Vec<u8> {
    let row = img.width * 3;
    let mut raw = Vec::with_capacity((row + 1) * img.height);
    for y in 0..img.height {
        raw.push(0); // filter type None
        raw.extend_from_slice(&img.data[y * row..(y + 1) * row]);
    }
    let z = zlib_fixed(&raw);
    let mut out = Vec::with_capacity(z.len() + 64);
    out.extend_from_slice(&[0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1A, b'\n']);
    let mut ihdr = [0u8; 13];
    ihdr[0..4].copy_from_slice(&(img.width as u32).to_be_bytes());
    ihdr[4..8].copy_from_slice(&(img.height as u32).to_be_bytes());
    ihdr[8] = 8; // bit depth
    ihdr[9] = 2; // colour type: truecolour
    // compression 0, filter 0, interlace 0
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"IDAT", &z);
    chunk(&mut out, b"IEND", &[]);
    out
}

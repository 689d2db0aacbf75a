//! The top-down renderer and its PNG encoder: pixels of known shapes, a PNG decoded back
//! by the test's own reader, and a picture of every registered environment.

use ites::math::Rng;
use ites::sim::ResetMode;
use ites::sim::registry;
use ites::sim::render::{
    self, BACKGROUND, Image, Kind, Rgb, Scene, Shape, Style, TRAJECTORY, TRAJECTORY_END, adler32, crc32,
};

fn px(img: &Image, x: usize, y: usize) -> Rgb {
    img.get(x, y).expect("pixel inside the image")
}

fn known_scene() -> Scene {
    Scene {
        min: [0.0, 0.0],
        max: [10.0, 5.0],
        shapes: vec![
            Shape::Rect { min: [1.025, 1.0], max: [3.0, 4.0], kind: Kind::Wall },
            Shape::Rect { min: [2.0, 1.0], max: [2.5, 2.0], kind: Kind::Unsafe },
            Shape::Circle { center: [7.0, 2.5], radius: 1.0, kind: Kind::Goal },
            Shape::Circle { center: [5.0, 4.0], radius: 0.5, kind: Kind::Hazard },
        ],
    }
}

#[test]
fn known_shapes_land_on_known_pixels() {
    // 10 × 5 world units at 200 px: 20 px per unit, 200 × 100 pixels, y up.
    let img = render::render(&known_scene(), &[], 200);
    assert_eq!((img.width(), img.height()), (200, 100));
    assert_eq!(img.data().len(), 200 * 100 * 3);
    let (wall, _) = Kind::Wall.style();
    let (goal, _) = Kind::Goal.style();
    assert_eq!(wall, Rgb(64, 64, 64));
    // Wall interior: world (2.0, 3.0) -> pixel (40, 40).
    assert_eq!(px(&img, 40, 40), wall);
    // The unsafe rectangle is drawn over the wall, translucent: world (2.25, 1.5) -> (45, 70).
    let u = px(&img, 45, 70);
    assert_eq!(u, Kind::Unsafe.color_over(wall));
    assert!(u.0 > wall.0 && u.1 < wall.1 + 1 && u != wall, "translucent red over grey: {u:?}");
    // Goal disc: centre (7, 2.5) -> (140, 50); radius 20 px.
    assert_eq!(px(&img, 140, 50), goal);
    assert_eq!(px(&img, 140 + 17, 50), goal);
    assert_eq!(px(&img, 140 + 22, 50), BACKGROUND);
    // Translucent hazard over the background: centre (5, 4) -> (100, 20).
    let hz = px(&img, 100, 20);
    assert_eq!(hz, Kind::Hazard.color_over(BACKGROUND));
    assert!(hz.0 > 200 && hz.1 < 200 && hz.2 < 200, "light red: {hz:?}");
    // Background far from everything.
    assert_eq!(px(&img, 190, 95), BACKGROUND);
    // Anti-aliased edge: the wall's left edge x = 1.025 is half-way through pixel 20.
    let e = px(&img, 20, 40);
    assert_eq!(px(&img, 19, 40), BACKGROUND);
    assert_eq!(px(&img, 21, 40), wall);
    for (c, w) in [(e.0, wall.0), (e.1, wall.1), (e.2, wall.2)] {
        let mid = (255 + w as i32) / 2;
        assert!((c as i32 - mid).abs() <= 2, "edge pixel {e:?} is half wall, half background");
    }
    // Exact counts: the fully covered pixels of the goal disc (centres within r - 0.5 px).
    let n = img.count(goal) as f32;
    let area = std::f32::consts::PI * 19.5 * 19.5;
    assert!((n - area).abs() < 0.05 * area, "goal pixels {n} vs area {area}");
}

#[test]
fn trajectory_and_markers_are_drawn() {
    let style = Style { trajectory_width_px: 4.0, marker_radius_px: 3.0, ..Style::for_width(200) };
    let traj: Vec<[f32; 2]> = (0..=18).map(|k| [0.5 + 0.5 * k as f32, 0.5]).collect();
    let img =
        render::render_with(&Scene { min: [0.0, 0.0], max: [10.0, 5.0], shapes: vec![] }, &traj, 200, &style);
    // y = 0.5 -> row 90 (the line's centre lies between rows 89 and 90).
    for x in [40, 100, 160] {
        assert_eq!(px(&img, x, 90), TRAJECTORY, "line at column {x}");
        assert_eq!(px(&img, x, 89), TRAJECTORY);
        assert_eq!(px(&img, x, 95), BACKGROUND, "line is about 4 px wide");
        assert_eq!(px(&img, x, 85), BACKGROUND);
    }
    // Start marker at (0.5, 0.5) -> (10, 90); end marker (black ring, line-coloured centre)
    // at (9.5, 0.5) -> (190, 90).
    assert_eq!(px(&img, 10, 90), Kind::Start.style().0);
    assert_eq!(px(&img, 190, 90), TRAJECTORY);
    let ring = img.data().chunks(3).filter(|p| p.iter().all(|&c| c < 60)).count();
    assert!(ring > 0, "end marker ring");
    assert_eq!(TRAJECTORY_END, Rgb(0, 0, 0));
    // Nothing above the line.
    assert_eq!(px(&img, 100, 10), BACKGROUND);
    // Non-finite points break the line and are not drawn.
    let broken = [[1.0, 2.5], [f32::NAN, 2.5], [9.0, 2.5]];
    let img = render::render_with(
        &Scene { min: [0.0, 0.0], max: [10.0, 5.0], shapes: vec![] },
        &broken,
        200,
        &style,
    );
    assert_eq!(px(&img, 100, 50), BACKGROUND, "no segment across the gap");
    assert_eq!(px(&img, 20, 50), Kind::Start.style().0);
}

/// The test's own bitwise CRC-32 (no table).
fn crc_bitwise(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { (c >> 1) ^ 0xEDB8_8320 } else { c >> 1 };
        }
    }
    !c
}

/// Inflates a zlib stream made of stored and fixed-Huffman deflate blocks (what our encoders
/// write), checking the header, the block framing and the Adler-32.
fn inflate(z: &[u8]) -> Vec<u8> {
    // zlib header: deflate, valid check bits, no preset dictionary.
    assert_eq!(z[0] & 0x0F, 8);
    assert_eq!((z[0] as u32 * 256 + z[1] as u32) % 31, 0);
    assert_eq!(z[1] & 0x20, 0);
    let mut pos = 16usize; // bit position
    let bit = |pos: &mut usize| -> u32 {
        let b = (z[*pos / 8] >> (*pos % 8)) & 1;
        *pos += 1;
        b as u32
    };
    let bits = |pos: &mut usize, n: u32| -> u32 { (0..n).fold(0, |v, k| v | bit(pos) << k) };
    let huff = |pos: &mut usize, n: u32| -> u32 { (0..n).fold(0, |v, _| (v << 1) | bit(pos)) };
    const LEN: [(usize, u32); 29] = [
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
    let dist = |code: usize| -> (usize, u32) {
        if code < 4 {
            (code + 1, 0)
        } else {
            let e = (code as u32 - 2) / 2;
            ((1 << (e + 1)) + 1 + ((code & 1) << e), e)
        }
    };
    let mut out = Vec::new();
    loop {
        let last = bit(&mut pos);
        let kind = bits(&mut pos, 2);
        match kind {
            0 => {
                pos = pos.div_ceil(8) * 8;
                let p = pos / 8;
                let len = u16::from_le_bytes([z[p], z[p + 1]]);
                let nlen = u16::from_le_bytes([z[p + 2], z[p + 3]]);
                assert_eq!(len, !nlen, "stored block length");
                out.extend_from_slice(&z[p + 4..p + 4 + len as usize]);
                pos = (p + 4 + len as usize) * 8;
            }
            1 => loop {
                let mut c = huff(&mut pos, 7);
                let sym = if c <= 0x17 {
                    256 + c
                } else {
                    c = (c << 1) | bit(&mut pos);
                    if (0x30..=0xBF).contains(&c) {
                        c - 0x30
                    } else if (0xC0..=0xC7).contains(&c) {
                        280 + c - 0xC0
                    } else {
                        c = (c << 1) | bit(&mut pos);
                        assert!((0x190..=0x1FF).contains(&c), "bad literal code");
                        144 + c - 0x190
                    }
                };
                match sym {
                    0..=255 => out.push(sym as u8),
                    256 => break,
                    _ => {
                        let (lb, le) = LEN[(sym - 257) as usize];
                        let len = lb + bits(&mut pos, le) as usize;
                        let dc = huff(&mut pos, 5) as usize;
                        assert!(dc < 30, "bad distance code");
                        let (db, de) = dist(dc);
                        let d = db + bits(&mut pos, de) as usize;
                        assert!(d <= out.len() && d <= 32_768, "distance {d} beyond the output");
                        for _ in 0..len {
                            out.push(out[out.len() - d]);
                        }
                    }
                }
            },
            _ => panic!("unexpected block type {kind}"),
        }
        if last == 1 {
            break;
        }
    }
    let p = pos.div_ceil(8);
    let be = u32::from_be_bytes([z[p], z[p + 1], z[p + 2], z[p + 3]]);
    assert_eq!(be, own_adler(&out), "Adler-32");
    assert_eq!(p + 4, z.len(), "trailing bytes");
    out
}

/// Decodes an 8-bit RGB PNG as our encoder writes it, checking every CRC and the zlib
/// stream. Returns (width, height, rgb bytes).
fn decode_png(png: &[u8]) -> (usize, usize, Vec<u8>) {
    assert_eq!(&png[..8], &[0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A], "signature");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    let mut i = 8;
    let (mut w, mut h) = (0usize, 0usize);
    let mut idat = Vec::new();
    let mut kinds = Vec::new();
    while i < png.len() {
        let len = be(&png[i..]) as usize;
        let kind = &png[i + 4..i + 8];
        let data = &png[i + 8..i + 8 + len];
        let crc = be(&png[i + 8 + len..]);
        assert_eq!(crc, crc_bitwise(&png[i + 4..i + 8 + len]), "CRC of {:?}", std::str::from_utf8(kind));
        match kind {
            b"IHDR" => {
                assert_eq!(len, 13);
                w = be(&data[0..]) as usize;
                h = be(&data[4..]) as usize;
                assert_eq!(&data[8..13], &[8, 2, 0, 0, 0], "8-bit truecolour, no interlace");
            }
            b"IDAT" => idat.extend_from_slice(data),
            b"IEND" => assert_eq!(len, 0),
            _ => panic!("unexpected chunk"),
        }
        kinds.push(kind.to_vec());
        i += 12 + len;
    }
    assert_eq!(i, png.len());
    assert_eq!(kinds.first().map(|k| &k[..]), Some(&b"IHDR"[..]));
    assert_eq!(kinds.last().map(|k| &k[..]), Some(&b"IEND"[..]));
    let raw = inflate(&idat);
    // Scanlines: filter byte 0, then the row.
    assert_eq!(raw.len(), h * (3 * w + 1));
    let mut rgb = Vec::with_capacity(w * h * 3);
    for row in raw.chunks(3 * w + 1) {
        assert_eq!(row[0], 0, "filter None");
        rgb.extend_from_slice(&row[1..]);
    }
    (w, h, rgb)
}

fn own_adler(b: &[u8]) -> u32 {
    let (mut a, mut s) = (1u64, 0u64);
    for &x in b {
        a = (a + x as u64) % 65_521;
        s = (s + a) % 65_521;
    }
    ((s << 16) | a) as u32
}

#[test]
fn checksums_match_known_values() {
    assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    assert_eq!(crc32(b""), 0);
    assert_eq!(adler32(b"Wikipedia"), 0x11E6_0398);
    assert_eq!(adler32(b""), 1);
    let long: Vec<u8> = (0..200_000u32).map(|i| (i * 7 + i / 13) as u8).collect();
    assert_eq!(adler32(&long), own_adler(&long));
    assert_eq!(crc32(&long), crc_bitwise(&long));
}

/// Both zlib writers inflate back to their input: empty, tiny, random (incompressible),
/// long runs, and periodic data with matches at every distance code.
#[test]
fn zlib_streams_inflate_to_their_input() {
    let mut cases: Vec<Vec<u8>> = vec![vec![], vec![7], vec![1, 2], vec![0; 100_000]];
    let mut x = 12345u32;
    cases.push(
        (0..70_000)
            .map(|_| {
                x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                (x >> 24) as u8
            })
            .collect(),
    );
    for period in [1usize, 2, 3, 5, 17, 255, 1000, 4097, 20_000, 32_768, 40_000] {
        cases.push((0..120_000).map(|i| ((i % period) * 31 % 251) as u8).collect());
    }
    for raw in &cases {
        assert_eq!(&inflate(&render::zlib_stored(raw)), raw, "stored, {} bytes", raw.len());
        assert_eq!(&inflate(&render::zlib_fixed(raw)), raw, "fixed, {} bytes", raw.len());
    }
    // Runs compress: 100 000 zeros take well under a kilobyte.
    assert!(render::zlib_fixed(&cases[3]).len() < 1000);
}

#[test]
fn png_is_valid_and_decodes_to_the_image() {
    let traj = [[0.5, 0.5], [5.0, 4.5], [9.5, 0.5]];
    let img = render::render(&known_scene(), &traj, 300);
    let png = render::encode_png(&img);
    let (w, h, rgb) = decode_png(&png);
    assert_eq!((w, h), (300, 150));
    assert_eq!(rgb, img.data());
    // Mostly flat colour: far smaller than the 135 150 raw bytes.
    assert!(png.len() < 135_150 / 10, "PNG of {} bytes", png.len());
    assert_eq!(render::render_png(&known_scene(), &traj, 300), png);
    // A 1 × 1 image still makes a valid file.
    let tiny = Image::new(1, 1, Rgb(1, 2, 3));
    let (w, h, rgb) = decode_png(&render::encode_png(&tiny));
    assert_eq!((w, h, rgb), (1, 1, vec![1, 2, 3]));
    // write_png writes the same bytes.
    let path = std::env::temp_dir().join(format!("ites-sim-render-{}.png", std::process::id()));
    render::write_png(&path, &known_scene(), &traj, 300).unwrap();
    let back = std::fs::read(&path).unwrap();
    let _ = std::fs::remove_file(&path);
    assert_eq!(back, png);
}

#[test]
fn every_registered_environment_renders() {
    assert!(matches!(registry::make("NoSuchEnv"), Err(ites::sim::SimError::UnknownEnv(_))));
    for name in registry::names() {
        // Names match without regard to ASCII case; the spec keeps the registered spelling.
        let lower = registry::make(&name.to_ascii_lowercase()).unwrap();
        assert_eq!(lower.spec().name, *name);
        assert!(!registry::description(name).unwrap().is_empty());
        let mut env = registry::make(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(env.spec().name, *name);
        env.reset(&mut Rng::stream(21, "reset"), ResetMode::Train);
        let mut act = Rng::stream(21, "actions");
        let dim = env.spec().action_dim;
        let (lo, hi) = (env.spec().action_low.clone(), env.spec().action_high.clone());
        let mut a = vec![0.0f32; dim];
        let ag = env.achieved_goal();
        let mut traj = vec![[ag[0], ag[1]]];
        for _ in 0..20 {
            for i in 0..dim {
                a[i] = act.range_f32(lo[i], hi[i]);
            }
            let s = env.step(&a).unwrap();
            let ag = env.achieved_goal();
            traj.push([ag[0], ag[1]]);
            if s.terminated || s.truncated {
                break;
            }
        }
        let scene = env.scene();
        assert!(scene.max[0] > scene.min[0] && scene.max[1] > scene.min[1], "{name}: empty view");
        let img = render::render(&scene, &traj, 400);
        assert_eq!(img.width(), 400);
        let aspect = (scene.max[1] - scene.min[1]) / (scene.max[0] - scene.min[0]);
        assert!((img.height() as f32 - 400.0 * aspect).abs() <= 1.0, "{name}: height");
        // The environment's walls / hazards / unsafe regions and its goal appear in their
        // colours (over the background, or over a wall), and the start marker is drawn.
        let (wall, _) = Kind::Wall.style();
        let mut kinds_seen = 0;
        for kind in [Kind::Wall, Kind::Hazard, Kind::Unsafe, Kind::Goal] {
            let present = scene.shapes.iter().any(|s| match s {
                Shape::Rect { kind: k, .. } | Shape::Circle { kind: k, .. } => *k == kind,
            });
            if present {
                let n = img.count(kind.color_over(BACKGROUND)) + img.count(kind.color_over(wall));
                assert!(n > 0, "{name}: no pixel of {kind:?}");
                kinds_seen += 1;
            }
        }
        assert!(kinds_seen >= 2, "{name}: the scene shows too little");
        // The trajectory's end marker sits on its last point.
        let last = traj[traj.len() - 1];
        let scale = 400.0 / (scene.max[0] - scene.min[0]);
        let (x, y) = ((last[0] - scene.min[0]) * scale, (scene.max[1] - last[1]) * scale);
        assert_eq!(px(&img, x as usize, y as usize), TRAJECTORY, "{name}: end marker");
        assert!(img.count(BACKGROUND) > 0 || scene.shapes.len() > 1, "{name}");
        // Write the pictures when asked (for looking at them).
        if let Ok(dir) = std::env::var("ITES_RENDER_DIR") {
            render::write_png(format!("{dir}/{name}.png"), &scene, &traj, 600).unwrap();
        }
    }
}

//! PNG output of plots through the kernel's own encoder (`ites::sim::render`).

use ites::sim::render::{Image, Rgb, encode_png};

/// Encodes a `width × height` RGB buffer (row-major, 3 bytes a pixel) as PNG.
pub fn encode_rgb(width: usize, height: usize, rgb: &[u8]) -> Vec<u8> {
    let mut img = Image::new(width, height, Rgb(255, 255, 255));
    for y in 0..height {
        for x in 0..width {
            let i = (y * width + x) * 3;
            img.blend_pixel(x, y, Rgb(rgb[i], rgb[i + 1], rgb[i + 2]), 1.0);
        }
    }
    encode_png(&img)
}

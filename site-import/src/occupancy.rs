//! The map image, pixel by pixel, as map_server's occupancy values.
//!
//! Each pixel gets the value ROS 2 map_server (nav2) would publish for it: 0 free, 100 occupied, −1
//! unknown, 1..=99 a probability (scale and raw modes). Let `shade` be the pixel's brightness in
//! `[0, 1]`: the mean of its red, green and blue samples over the image's largest sample value (a grey
//! pixel's one sample over it), with the alpha sample averaged in as a fourth channel in trinary mode
//! when the image has one. The occupancy is `occ = shade` when `negate` is set, else `1 − shade`. Then:
//!
//! | mode | value |
//! |---|---|
//! | trinary | 100 if `occ > occupied_thresh`; else 0 if `occ < free_thresh`; else −1 |
//! | scale | −1 if the pixel is not fully opaque; else as trinary, but `rint(100 · (occ − free_thresh) / (occupied_thresh − free_thresh))` between the thresholds |
//! | raw | `round(255 · shade)` if it is in `0..=100`, else −1 (negate does not apply) |
//!
//! A pixel is **free** exactly when its value is 0; occupied, unknown and in-between pixels are not.
//! Row 0 is the image's top row, the map's northern edge.
//!
//! PGM (P2 and P5, any largest value up to 65535, so 8 and 16 bits) is read here: the format is a
//! header of four numbers and the samples. PNG is read by the `image` crate.

use crate::meta::{read_file, MapMeta, Mode};
use crate::ImportError;

/// Largest image side read, in pixels.
pub const MAX_IMAGE_SIDE: u32 = 16_384;
/// Largest image file read.
pub const MAX_IMAGE_BYTES: u64 = 1 << 30;

/// A map image's occupancy values, row 0 the top (northern) row.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Pixels {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// map_server's value per pixel, row-major: 0 free, 100 occupied, −1 unknown, else in between.
    pub values: Vec<i8>,
}

impl Pixels {
    /// Whether pixel `(column, row)` is free (value 0).
    pub fn free(&self, column: u32, row: u32) -> bool {
        self.values[row as usize * self.width as usize + column as usize] == 0
    }
}

/// The rule of map_server that turns one pixel into its value.
#[derive(Clone, Copy, Debug)]
struct Rule {
    mode: Mode,
    negate: bool,
    occupied: f64,
    free: f64,
}

impl Rule {
    /// The value of a pixel of colour samples `colour` (one grey or red, green, blue), alpha `alpha`
    /// if the image has an alpha channel, every sample in `0..=max`.
    fn value(&self, colour: &[u32], alpha: Option<u32>, max: u32) -> i8 {
        let mut sum: f64 = colour.iter().map(|&c| f64::from(c)).sum();
        let mut channels = colour.len().max(1) as f64;
        if colour.len() == 1 {
            // A grey pixel is red = green = blue.
            sum *= 3.0;
            channels = 3.0;
        }
        if let (Mode::Trinary, Some(a)) = (self.mode, alpha) {
            sum += f64::from(a);
            channels += 1.0;
        }
        let shade = sum / channels / f64::from(max);
        let occ = if self.negate { shade } else { 1.0 - shade };
        match self.mode {
            Mode::Trinary => self.threshold(occ).unwrap_or(-1),
            Mode::Scale => {
                if alpha.is_some_and(|a| a != max) {
                    return -1;
                }
                self.threshold(occ).unwrap_or_else(|| {
                    let v = ((occ - self.free) / (self.occupied - self.free) * 100.0).round_ties_even();
                    if (0.0..=100.0).contains(&v) {
                        v as i8
                    } else {
                        -1
                    }
                })
            }
            Mode::Raw => {
                let v = (shade * 255.0).round();
                if (0.0..=100.0).contains(&v) {
                    v as i8
                } else {
                    -1
                }
            }
        }
    }

    fn threshold(&self, occ: f64) -> Option<i8> {
        if self.occupied < occ {
            Some(100)
        } else if occ < self.free {
            Some(0)
        } else {
            None
        }
    }
}

/// Reads the image `meta` names and classifies its pixels.
///
/// # Errors
/// [`ImportError::Read`] if it cannot be read, [`ImportError::Image`] if it is not a PGM or PNG this
/// reads, is truncated, or is larger than [`MAX_IMAGE_SIDE`] a side.
pub fn read(meta: &MapMeta) -> Result<Pixels, ImportError> {
    let path = meta.image.as_path();
    let bytes = read_file(path, MAX_IMAGE_BYTES)?;
    let rule = Rule { mode: meta.mode, negate: meta.negate, occupied: meta.occupied_thresh, free: meta.free_thresh };
    let bad = |why: String| ImportError::Image { path: path.to_path_buf(), why };
    match bytes.get(..2) {
        Some(b"P2") | Some(b"P5") => pgm(&bytes, rule).map_err(bad),
        Some(_) if bytes.starts_with(b"\x89PNG\r\n\x1a\n") => png(&bytes, rule).map_err(bad),
        _ => Err(bad("not a PGM (P2 or P5) or PNG image".into())),
    }
}

fn check_size(width: u32, height: u32) -> Result<(), String> {
    if width == 0 || height == 0 {
        return Err(format!("image of {width}x{height} pixels is empty"));
    }
    if width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(format!("image of {width}x{height} pixels: larger than {MAX_IMAGE_SIDE} pixels a side"));
    }
    Ok(())
}

/// A PGM's header fields and where its samples start.
fn pgm_header(bytes: &[u8]) -> Result<([u32; 3], usize), String> {
    let mut at = 2;
    let mut fields = [0u32; 3];
    for (k, name) in ["width", "height", "largest value"].into_iter().enumerate() {
        // Whitespace and comments (from '#' to the end of the line) before each field.
        loop {
            match bytes.get(at) {
                Some(b) if b.is_ascii_whitespace() => at += 1,
                Some(b'#') => {
                    while bytes.get(at).is_some_and(|&b| b != b'\n') {
                        at += 1;
                    }
                }
                _ => break,
            }
        }
        let start = at;
        while bytes.get(at).is_some_and(u8::is_ascii_digit) {
            at += 1;
        }
        let digits = std::str::from_utf8(&bytes[start..at]).unwrap_or("");
        fields[k] = match digits.parse::<u32>() {
            Ok(v) => v,
            Err(_) if digits.is_empty() => return Err(format!("PGM header: {name} missing or not a number (byte {start})")),
            Err(_) => return Err(format!("PGM header: {name} {digits} is too large")),
        };
    }
    // Exactly one whitespace byte ends the header.
    if !bytes.get(at).is_some_and(u8::is_ascii_whitespace) {
        return Err(format!("PGM header: no whitespace after the largest value (byte {at})"));
    }
    Ok((fields, at + 1))
}

fn pgm(bytes: &[u8], rule: Rule) -> Result<Pixels, String> {
    let ([width, height, max], start) = pgm_header(bytes)?;
    check_size(width, height)?;
    if max == 0 || max > 65_535 {
        return Err(format!("PGM header: largest value {max} is outside 1..=65535"));
    }
    let count = width as usize * height as usize;
    let data = &bytes[start..];
    let mut values = Vec::with_capacity(count);
    let mut push = |i: usize, v: u32| -> Result<(), String> {
        if v > max {
            return Err(format!("pixel {} of row {} is {v}, above the largest value {max}", i % width as usize, i / width as usize));
        }
        values.push(rule.value(&[v], None, max));
        Ok(())
    };
    if bytes[1] == b'5' {
        let per = if max < 256 { 1 } else { 2 };
        if data.len() < count * per {
            return Err(format!("truncated: {width}x{height} pixels of {per} byte(s) need {} bytes after the header, found {}", count * per, data.len()));
        }
        for i in 0..count {
            let v = if per == 1 { u32::from(data[i]) } else { u32::from(u16::from_be_bytes([data[2 * i], data[2 * i + 1]])) };
            push(i, v)?;
        }
    } else {
        let mut words = data.split(u8::is_ascii_whitespace).filter(|w| !w.is_empty());
        for i in 0..count {
            let word = words.next().ok_or_else(|| format!("truncated: {width}x{height} pixels, found {i}"))?;
            let v = std::str::from_utf8(word).ok().and_then(|w| w.parse::<u32>().ok()).ok_or_else(|| format!("pixel {i}: {:?} is not a number", String::from_utf8_lossy(word)))?;
            push(i, v)?;
        }
    }
    Ok(Pixels { width, height, values })
}

fn png(bytes: &[u8], rule: Rule) -> Result<Pixels, String> {
    use image::{ColorType, ImageDecoder};
    let mut decoder = image::codecs::png::PngDecoder::new(std::io::Cursor::new(bytes)).map_err(|e| format!("PNG: {e}"))?;
    let (width, height) = decoder.dimensions();
    check_size(width, height)?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits.max_alloc = Some(8 * u64::from(MAX_IMAGE_SIDE) * u64::from(MAX_IMAGE_SIDE));
    decoder.set_limits(limits).map_err(|e| format!("PNG: {e}"))?;
    let colour = decoder.color_type();
    let image = image::DynamicImage::from_decoder(decoder).map_err(|e| format!("PNG: {e}"))?;
    let alpha = colour.has_alpha();
    let grey = matches!(colour, ColorType::L8 | ColorType::La8 | ColorType::L16 | ColorType::La16);
    let mut values = Vec::with_capacity(width as usize * height as usize);
    let mut classify = |p: [u32; 4], max: u32| {
        let colour: &[u32] = if grey { &p[..1] } else { &p[..3] };
        values.push(rule.value(colour, alpha.then_some(p[3]), max));
    };
    if colour.bytes_per_pixel() / colour.channel_count() > 1 {
        for p in image.to_rgba16().pixels() {
            classify(p.0.map(u32::from), 65_535);
        }
    } else {
        for p in image.to_rgba8().pixels() {
            classify(p.0.map(u32::from), 255);
        }
    }
    Ok(Pixels { width, height, values })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trinary(negate: bool) -> Rule {
        Rule { mode: Mode::Trinary, negate, occupied: 0.65, free: 0.196 }
    }

    #[test]
    fn map_saver_grey_levels_read_back_as_map_saver_wrote_them() {
        // map_saver writes free 254, occupied 0, unknown 205.
        let r = trinary(false);
        assert_eq!(r.value(&[254], None, 255), 0);
        assert_eq!(r.value(&[0], None, 255), 100);
        assert_eq!(r.value(&[205], None, 255), -1);
        // Negated: dark is free.
        assert_eq!(trinary(true).value(&[0], None, 255), 0);
        // 16 bits: the same shades.
        assert_eq!(r.value(&[254 * 257], None, 65_535), 0);
    }

    #[test]
    fn thresholds_are_strict_and_scale_and_raw_follow_map_server() {
        let r = Rule { mode: Mode::Trinary, negate: false, occupied: 0.5, free: 0.5 };
        // occ exactly 0.5 is neither above occupied nor below free.
        assert_eq!(r.value(&[1], None, 2), -1);
        let s = Rule { mode: Mode::Scale, negate: false, occupied: 0.8, free: 0.2 };
        // occ 0.5: halfway, 50.
        assert_eq!(s.value(&[1], None, 2), 50);
        assert_eq!(s.value(&[255, 255, 255], Some(254), 255), -1);
        assert_eq!(s.value(&[255, 255, 255], Some(255), 255), 0);
        let raw = Rule { mode: Mode::Raw, negate: true, occupied: 0.65, free: 0.2 };
        assert_eq!(raw.value(&[0], None, 255), 0);
        assert_eq!(raw.value(&[100], None, 255), 100);
        assert_eq!(raw.value(&[101], None, 255), -1);
        // Trinary with alpha: a transparent white pixel is averaged with alpha 0.
        assert_eq!(trinary(false).value(&[255, 255, 255], Some(0), 255), -1);
        assert_eq!(trinary(false).value(&[255, 255, 255], Some(255), 255), 0);
    }
}

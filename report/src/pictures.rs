//! Pictures of one recorded capture (the paper's Fig. 14): a PNG filmstrip of evenly spaced
//! moments with their times, and an animated GIF. The frames come from the caller (MuJoCo's
//! renderer in `capture render`); nothing here renders.

use std::path::Path;

use plotters::prelude::*;

use crate::{ReportError, Result};

/// One rendered moment: packed RGB rows, `width × height` pixels.
#[derive(Debug, Clone, Copy)]
pub struct Still<'a> {
    /// Simulated time, s.
    pub time_s: f64,
    pub width: u32,
    pub height: u32,
    pub rgb: &'a [u8],
}

fn write_error(path: &Path, message: impl std::fmt::Display) -> ReportError {
    ReportError::Write {
        path: path.display().to_string(),
        message: message.to_string(),
    }
}

/// `count` indices spread evenly over `0..len`, first and last included.
pub fn evenly_spaced(len: usize, count: usize) -> Vec<usize> {
    if len == 0 {
        return Vec::new();
    }
    if count <= 1 || len == 1 {
        return vec![len - 1];
    }
    let mut indices: Vec<usize> = (0..count)
        .map(|k| ((k * (len - 1)) as f64 / (count - 1) as f64).round() as usize)
        .collect();
    indices.dedup();
    indices
}

/// Tiles the stills in rows of four, each captioned with its simulated time when a font is
/// registered (the plots' DejaVu Sans), into one PNG. Every still has the first one's size.
pub fn write_filmstrip(path: &Path, stills: &[Still<'_>]) -> Result<()> {
    let Some(first) = stills.first() else {
        return Err(write_error(path, "no frames to put in it"));
    };
    let (w, h) = (first.width, first.height);
    if let Some(odd) = stills.iter().find(|s| (s.width, s.height) != (w, h)) {
        return Err(write_error(
            path,
            format!("a {}×{} frame among {w}×{h} ones", odd.width, odd.height),
        ));
    }
    let columns = stills.len().min(4) as u32;
    let rows = stills.len().div_ceil(4) as u32;
    let caption = 24;
    let root = BitMapBackend::new(path, (columns * w, rows * (h + caption))).into_drawing_area();
    root.fill(&WHITE).map_err(|e| ReportError::draw(path, e))?;
    let captions = crate::plot::font_ready();
    for (k, still) in stills.iter().enumerate() {
        let (x, y) = ((k as u32 % 4) * w, (k as u32 / 4) * (h + caption));
        let element = BitMapElement::with_owned_buffer(
            (x as i32, y as i32),
            (still.width, still.height),
            still.rgb.to_vec(),
        )
        .ok_or_else(|| ReportError::draw(path, "a frame's buffer does not match its size"))?;
        root.draw(&element)
            .map_err(|e| ReportError::draw(path, e))?;
        if captions {
            root.draw_text(
                &format!("t = {:.1} s", still.time_s),
                &("sans-serif", 16).into_text_style(&root),
                (x as i32 + 6, (y + h) as i32 + 4),
            )
            .map_err(|e| ReportError::draw(path, e))?;
        }
    }
    root.present().map_err(|e| ReportError::draw(path, e))?;
    Ok(())
}

/// An animated GIF of all stills, `interval_s` of simulated time apart, played at 4× speed;
/// the last one is held for 2 s.
pub fn write_gif(path: &Path, stills: &[Still<'_>], interval_s: f64) -> Result<()> {
    let Some(first) = stills.first() else {
        return Err(write_error(path, "no frames to put in it"));
    };
    let size =
        |v: u32| u16::try_from(v).map_err(|_| write_error(path, "a frame too large for a GIF"));
    let (w, h) = (size(first.width)?, size(first.height)?);
    let file = std::fs::File::create(path).map_err(|e| write_error(path, e))?;
    let mut encoder = gif::Encoder::new(std::io::BufWriter::new(file), w, h, &[])
        .map_err(|e| write_error(path, e))?;
    encoder
        .set_repeat(gif::Repeat::Infinite)
        .map_err(|e| write_error(path, e))?;
    // GIF delays are in hundredths of a second.
    let delay = ((interval_s / 4.0) * 100.0).round().clamp(2.0, 500.0) as u16;
    for (k, still) in stills.iter().enumerate() {
        if (still.width, still.height) != (first.width, first.height)
            || still.rgb.len() != 3 * still.width as usize * still.height as usize
        {
            return Err(write_error(
                path,
                "a frame's buffer does not match the first's size",
            ));
        }
        let mut frame = gif::Frame::from_rgb_speed(w, h, still.rgb, 10);
        frame.delay = if k + 1 == stills.len() { 200 } else { delay };
        encoder
            .write_frame(&frame)
            .map_err(|e| write_error(path, e))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filmstrip_moments_include_both_ends() {
        assert_eq!(evenly_spaced(10, 4), [0, 3, 6, 9]);
        assert_eq!(evenly_spaced(3, 8), [0, 1, 2]);
        assert_eq!(evenly_spaced(5, 1), [4]);
        assert!(evenly_spaced(0, 4).is_empty());
    }

    #[test]
    fn the_gif_holds_every_still_and_the_filmstrip_tiles_them_in_rows_of_four() {
        let dir = tempfile::tempdir().expect("temp dir");
        let (w, h) = (8u32, 6u32);
        let pixels: Vec<Vec<u8>> = (0..5u8)
            .map(|k| vec![40 * k; 3 * (w * h) as usize])
            .collect();
        let stills: Vec<Still<'_>> = pixels
            .iter()
            .enumerate()
            .map(|(k, rgb)| Still {
                time_s: k as f64 * 0.5,
                width: w,
                height: h,
                rgb,
            })
            .collect();
        let gif_path = dir.path().join("a.gif");
        write_gif(&gif_path, &stills, 0.5).expect("gif");
        let mut decoder = gif::DecodeOptions::new();
        decoder.set_color_output(gif::ColorOutput::RGBA);
        let mut decoder = decoder
            .read_info(std::fs::File::open(&gif_path).expect("open gif"))
            .expect("gif header");
        let mut delays = Vec::new();
        while let Some(frame) = decoder.read_next_frame().expect("gif frame") {
            delays.push(frame.delay);
        }
        // 0.5 s of simulated time at 4× speed: 12.5 hundredths, rounded; the last held 2 s.
        assert_eq!(delays, [13, 13, 13, 13, 200]);

        let strip = dir.path().join("strip.png");
        write_filmstrip(&strip, &stills).expect("filmstrip");
        let bytes = std::fs::read(&strip).expect("read filmstrip");
        assert_eq!(&bytes[1..4], b"PNG");
        // IHDR: width and height, big-endian, at bytes 16..24: 4 columns, 2 rows of h + 24.
        let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
        assert_eq!(
            (be(&bytes[16..20]), be(&bytes[20..24])),
            (4 * w, 2 * (h + 24))
        );

        let ragged = [
            stills[0],
            Still {
                width: 4,
                ..stills[1]
            },
        ];
        assert!(write_filmstrip(&dir.path().join("r.png"), &ragged).is_err());
        assert!(write_gif(&dir.path().join("r.gif"), &ragged, 0.5).is_err());
        assert!(write_gif(&dir.path().join("e.gif"), &[], 0.5).is_err());
    }
}

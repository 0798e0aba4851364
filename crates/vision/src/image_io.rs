//! Image files and encoded frames in pure Rust (the `image` crate): 8-bit gray PNG and JPEG
//! written, PNG, JPEG, BMP, TIFF and PGM/PPM read.
//!
//! Why not OpenCV's `imgcodecs`: linking it loads about 80 more shared libraries (GDAL, the
//! DICOM dictionary, OpenEXR, ...) into every process that links this crate, which cost
//! `quadd` ≈ 0.1 s at each start (issue 27). These encoders are checked against OpenCV's own
//! decoder in the tests.

use std::path::Path;

use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder as _};
use opencv::core::Mat;
use opencv::prelude::*;

use crate::error::{Result, VisionError};

/// PNG compression effort.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PngCompression {
    /// Fastest (for logs written while flying).
    Fast,
    /// Smaller files, slower (for files written once, such as a printed pad).
    Best,
}

fn encode_error(what: &str, e: &image::ImageError) -> VisionError {
    VisionError::InvalidConfig(format!("cannot encode the {what}: {e}"))
}

fn check_len(pixels: &[u8], width: u32, height: u32) -> Result<()> {
    if pixels.len() as u64 != u64::from(width) * u64::from(height) || width == 0 || height == 0 {
        return Err(VisionError::InvalidConfig(format!(
            "a {width} x {height} gray image needs {} bytes, got {}",
            u64::from(width) * u64::from(height),
            pixels.len()
        )));
    }
    Ok(())
}

/// Encodes the 8-bit gray image `pixels` (row-major, `width` × `height`) as PNG into `out`
/// (cleared first).
pub fn encode_png_gray(
    pixels: &[u8],
    width: u32,
    height: u32,
    compression: PngCompression,
    out: &mut Vec<u8>,
) -> Result<()> {
    check_len(pixels, width, height)?;
    out.clear();
    let (c, f) = match compression {
        PngCompression::Fast => (CompressionType::Fast, FilterType::Adaptive),
        PngCompression::Best => (CompressionType::Best, FilterType::Adaptive),
    };
    PngEncoder::new_with_quality(&mut *out, c, f)
        .write_image(pixels, width, height, ExtendedColorType::L8)
        .map_err(|e| encode_error("PNG", &e))
}

/// Encodes the 8-bit gray image `pixels` (row-major, `width` × `height`) as baseline JPEG of
/// `quality` (1–100, the IJG scale) into `out` (cleared first).
pub fn encode_jpeg_gray(
    pixels: &[u8],
    width: u32,
    height: u32,
    quality: u8,
    out: &mut Vec<u8>,
) -> Result<()> {
    check_len(pixels, width, height)?;
    if !(1..=100).contains(&quality) {
        return Err(VisionError::InvalidConfig(format!(
            "JPEG quality {quality} is outside 1..=100"
        )));
    }
    out.clear();
    JpegEncoder::new_with_quality(&mut *out, quality)
        .write_image(pixels, width, height, ExtendedColorType::L8)
        .map_err(|e| encode_error("JPEG", &e))
}

/// The pixels of a continuous 8-bit single-channel `Mat` (what the renderer and the pad
/// printer make), with its width and height.
pub fn gray_pixels(img: &Mat) -> Result<(&[u8], u32, u32)> {
    if img.typ() != opencv::core::CV_8UC1 || !img.is_continuous() {
        return Err(VisionError::InvalidConfig(format!(
            "expected a continuous 8-bit gray image, got OpenCV type {}",
            img.typ()
        )));
    }
    let (w, h) = (img.cols().max(0) as u32, img.rows().max(0) as u32);
    Ok((img.data_bytes()?, w, h))
}

/// Reads the image file `path` as 8-bit gray: PNG, JPEG, BMP, TIFF and PGM/PPM (the format
/// from the content, not the extension), decoded in pure Rust by the `image` crate. Colour is
/// converted to luma with its Rec. 709 weights, 16-bit samples are scaled to 8 bits; gray
/// files pass through unchanged. Errors name the file.
pub fn read_gray(path: &Path) -> Result<Mat> {
    let io = |reason: String| VisionError::Io {
        path: path.to_path_buf(),
        reason,
    };
    let decoded = image::ImageReader::open(path)
        .map_err(|e| io(e.to_string()))?
        .with_guessed_format()
        .map_err(|e| io(e.to_string()))?
        .decode()
        .map_err(|e| io(format!("not a readable image ({e})")))?;
    let gray = decoded.into_luma8();
    let (w, h) = gray.dimensions();
    let (Ok(cols), Ok(rows)) = (i32::try_from(w), i32::try_from(h)) else {
        return Err(io(format!("{w} x {h} px is too large")));
    };
    if w == 0 || h == 0 {
        return Err(io("not a readable image (no pixels)".into()));
    }
    Ok(Mat::new_rows_cols_with_data(rows, cols, gray.as_raw())?.try_clone()?)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, reason = "tests: a panic is the failure report")]
mod tests {
    use super::*;
    use opencv::core::Vector;
    use opencv::imgcodecs;

    /// A test pattern: a gradient with a checkerboard over it (edges and flat areas).
    fn pattern(w: u32, h: u32) -> Vec<u8> {
        (0..h)
            .flat_map(|y| {
                (0..w).map(move |x| {
                    let g = ((x * 255) / w.max(1)) as u8;
                    if (x / 16 + y / 16) % 2 == 0 {
                        g
                    } else {
                        255 - g
                    }
                })
            })
            .collect()
    }

    fn decode_with_opencv(bytes: &[u8]) -> Mat {
        imgcodecs::imdecode(
            &Vector::<u8>::from_slice(bytes),
            imgcodecs::IMREAD_UNCHANGED,
        )
        .unwrap()
    }

    #[test]
    fn png_decodes_in_opencv_to_the_same_pixels() {
        let (w, h) = (97, 61);
        let px = pattern(w, h);
        for c in [PngCompression::Fast, PngCompression::Best] {
            let mut out = Vec::new();
            encode_png_gray(&px, w, h, c, &mut out).unwrap();
            let m = decode_with_opencv(&out);
            assert_eq!(
                (m.cols(), m.rows(), m.typ()),
                (97, 61, opencv::core::CV_8UC1)
            );
            assert_eq!(m.data_bytes().unwrap(), px.as_slice(), "{c:?}");
        }
    }

    #[test]
    fn jpeg_decodes_in_opencv_close_to_the_pixels_and_quality_trades_size_for_error() {
        let (w, h) = (160, 120);
        let px = pattern(w, h);
        let mut last: Option<(usize, f64)> = None;
        for q in [30u8, 60, 90] {
            let mut out = Vec::new();
            encode_jpeg_gray(&px, w, h, q, &mut out).unwrap();
            let m = decode_with_opencv(&out);
            assert_eq!((m.cols(), m.rows(), m.channels()), (160, 120, 1));
            let mse = m
                .data_bytes()
                .unwrap()
                .iter()
                .zip(&px)
                .map(|(&a, &b)| (f64::from(a) - f64::from(b)).powi(2))
                .sum::<f64>()
                / px.len() as f64;
            let psnr = 10.0 * (255.0f64 * 255.0 / mse).log10();
            assert!(psnr > 25.0, "quality {q}: PSNR {psnr:.1} dB");
            if let Some((size, prev_psnr)) = last {
                assert!(out.len() > size && psnr > prev_psnr, "quality {q}");
            }
            last = Some((out.len(), psnr));
        }
    }

    #[test]
    fn files_written_by_opencv_are_read_as_opencv_reads_them() {
        let dir = std::env::temp_dir().join(format!("quadd-image-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (w, h) = (64, 48);
        let px = pattern(w, h);
        let m = Mat::new_rows_cols_with_data(48, 64, &px)
            .unwrap()
            .try_clone()
            .unwrap();
        for ext in ["png", "bmp", "tiff", "pgm", "jpg"] {
            let p = dir.join(format!("x.{ext}"));
            assert!(imgcodecs::imwrite_def(&p, &m).unwrap());
            let ours = read_gray(&p).unwrap();
            let theirs = imgcodecs::imread(&p, imgcodecs::IMREAD_GRAYSCALE).unwrap();
            let a = ours.data_bytes().unwrap();
            let b = theirs.data_bytes().unwrap();
            assert_eq!(a.len(), b.len(), "{ext}");
            // Lossless formats: identical; JPEG: two decoders' IDCTs differ by rounding.
            let max = a.iter().zip(b).map(|(&x, &y)| x.abs_diff(y)).max().unwrap();
            assert!(
                max <= if ext == "jpg" { 2 } else { 0 },
                "{ext}: max diff {max}"
            );
        }
        let bad = dir.join("not-an-image.png");
        std::fs::write(&bad, b"hello").unwrap();
        let e = read_gray(&bad).unwrap_err().to_string();
        assert!(
            e.contains("not-an-image.png") && e.contains("not a readable image"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn wrong_sizes_and_qualities_are_refused() {
        let mut out = Vec::new();
        assert!(encode_png_gray(&[0; 10], 4, 4, PngCompression::Fast, &mut out).is_err());
        assert!(encode_jpeg_gray(&[0; 16], 4, 4, 0, &mut out).is_err());
        assert!(encode_jpeg_gray(&[0; 16], 4, 4, 101, &mut out).is_err());
    }
}

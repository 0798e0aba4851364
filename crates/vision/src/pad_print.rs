//! The configured landing pad as a printable sheet at 1:1 (`quadd pad`): SVG and PDF in
//! millimetres, PNG at a chosen resolution, so a user prints exactly what the stack looks for.
//!
//! # Sheet layout
//!
//! The sheet is the pad seen from above with pad north up: a marker centred at (north, east)
//! sits `east` to the right of and `north` above the touchdown point, its printed "up" is the
//! sheet's up (the marker frame of [`crate::pad`]). Each marker's black square (border
//! included) is exactly `size_m` wide; its bits are OpenCV's own (`aruco::draw_marker` drawn at
//! one pixel per cell, [`marker_bits`]).
//!
//! Margin rule, from the inside out:
//!
//! * every marker keeps a white **quiet zone** of `max(one cell, 10 mm)` around its square
//!   (a cell is `size_m / (bits + 2)`), on the sheet's outer edges and towards the lines and
//!   labels below (the configured spacing between two markers is printed as configured);
//! * each marker's **label** (`id N, S mm`, 4 mm text) sits just outside its quiet zone, below
//!   it if there is room (else above, else beside), never inside another marker's quiet zone;
//!   a label that fits nowhere is listed in the caption instead;
//! * the **touchdown cross** is two 0.5 mm lines through the origin (pad east and pad north),
//!   interrupted wherever they would enter a quiet zone or a label; the horizontal one runs
//!   into the side margins and the vertical one into the top margin, so the origin can be found
//!   (and the sheet aligned on the pad) even when a marker covers it, as the default pad's
//!   does. The content keeps at least 20 mm of cross arm around the origin;
//! * below the content, a strip with a **10 cm scale bar** and its label, the **pad-north
//!   arrow**, and a one-line **caption** (dictionary, "print at 100 %");
//! * a plain white **outer margin** of 10 mm on every side (printers cannot print to the edge).
//!
//! [`sheet`] gives the resulting size and where the touchdown point is.
//!
//! # Formats
//!
//! * SVG: `width`/`height` in `mm`, a viewBox in millimetres, every black marker cell one
//!   `<rect>` inside `<g id="marker-N">`.
//! * PDF 1.4, one page, MediaBox in points (mm · 72 / 25.4), filled rectangles and the base-14
//!   Helvetica (no embedded font). Larger than 200 inches (the PDF 1.4 page limit) is refused.
//! * PNG, 8-bit grey, encoded in memory ([`crate::image_io::encode_png_gray`], so the bytes can
//!   be written to a temporary name), with a `pHYs` chunk so image viewers print it at the right size. The
//!   sheet is `round(size · dpi / 0.0254)` pixels. Rounding: each marker's top-left corner and
//!   its side S are rounded to whole pixels on their own, and its cell edges sit at
//!   `round(i · S / n)` for i = 0..n (n cells across, border included), so every cell is a
//!   whole number of pixels (⌊S/n⌋ or ⌈S/n⌉), the side is within ½ px of `size_m · dpi /
//!   0.0254` and a marker centre within ½ px of its place. Every cell must be at least 1 px
//!   (else raise the dpi). Lines, bar and arrow snap to the pixel grid (at least 1 px); text is
//!   OpenCV's Hershey font.
//!
//! Files are written to a temporary name beside the target and renamed when whole
//! ([`write`]); an unknown extension or a dpi outside [[`DPI_MIN`], [`DPI_MAX`]] is an error.

use std::fmt::Write as _;
use std::path::Path;

use opencv::core::{self as cvcore, Mat, Point, Rect, Scalar, Vector};
use opencv::prelude::*;
use opencv::{aruco, imgproc};

use crate::error::{Result, VisionError};
use crate::pad::{PadConfig, parse_dictionary};

/// Default PNG resolution \[dots per inch\].
pub const DPI_DEFAULT: u32 = 300;
/// Lowest accepted PNG resolution \[dpi\].
pub const DPI_MIN: u32 = 72;
/// Highest accepted PNG resolution \[dpi\].
pub const DPI_MAX: u32 = 2400;
/// White margin on every side of the sheet \[m\].
pub const OUTER_MARGIN_M: f64 = 0.010;
/// Least quiet zone around a marker \[m\] (it is at least one cell).
pub const QUIET_ZONE_MIN_M: f64 = 0.010;
/// Length of the scale bar \[m\].
pub const SCALE_BAR_M: f64 = 0.100;
/// Largest PNG accepted \[pixels\] (256 Mpx, 256 MB of grey).
pub const PNG_MAX_PIXELS: u64 = 1 << 28;

// Layout constants, millimetres.
const MARGIN: f64 = OUTER_MARGIN_M * 1000.0;
const QUIET_MIN: f64 = QUIET_ZONE_MIN_M * 1000.0;
const BAR: f64 = SCALE_BAR_M * 1000.0;
const LINE_W: f64 = 0.5;
const LINE_CLEAR: f64 = 1.0;
/// Shortest cross segment drawn (shorter stubs look like dirt) \[mm\].
const MIN_SEGMENT: f64 = 2.0;
const CROSS_ARM: f64 = 20.0;
const CROSS_INSET: f64 = 3.0;
const LABEL_SIZE: f64 = 4.0;
const LABEL_GAP: f64 = 1.5;
const TEXT_SIZE: f64 = 3.5;
const STRIP_GAP: f64 = 6.0;
const STRIP_ROW: f64 = 20.0;
const CAPTION_ROW: f64 = 6.0;
/// Conservative average advance of Helvetica/Hershey text, in em, for layout boxes.
const EM_ADVANCE: f64 = 0.6;
/// PDF 1.4's largest page side \[pt\] (200 in).
const PDF_MAX_PT: f64 = 14_400.0;

/// Output format, from the file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PrintFormat {
    /// Scalable vector graphics in millimetres.
    Svg,
    /// PDF 1.4, one page.
    Pdf,
    /// 8-bit grey PNG at a resolution in dpi.
    Png,
}

impl PrintFormat {
    /// The format named by `path`'s extension (`.svg`, `.pdf`, `.png`, any case).
    pub fn from_path(path: &Path) -> Result<Self> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("svg") => Ok(Self::Svg),
            Some("pdf") => Ok(Self::Pdf),
            Some("png") => Ok(Self::Png),
            _ => Err(VisionError::InvalidConfig(format!(
                "{}: the pad is printed as .svg, .pdf or .png (the extension chooses), got {}",
                path.display(),
                ext.map_or_else(|| "no extension".to_string(), |e| format!(".{e}"))
            ))),
        }
    }

    /// The file extension, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            Self::Svg => "svg",
            Self::Pdf => "pdf",
            Self::Png => "png",
        }
    }
}

/// The printed sheet: its physical size and where the touchdown point (pad origin) is on it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sheet {
    /// Width \[m\].
    pub width_m: f64,
    /// Height \[m\].
    pub height_m: f64,
    /// Touchdown point from the sheet's left edge \[m\].
    pub origin_x_m: f64,
    /// Touchdown point from the sheet's top edge \[m\].
    pub origin_y_m: f64,
}

impl Sheet {
    /// Where the pad point (`north_m`, `east_m`) is on the sheet: (from the left edge, from the
    /// top edge) \[m\].
    pub fn to_sheet(&self, north_m: f64, east_m: f64) -> (f64, f64) {
        (self.origin_x_m + east_m, self.origin_y_m - north_m)
    }

    /// Pixel size (width, height) of the PNG at `dpi`: `round(size · dpi / 0.0254)`.
    pub fn png_size_px(&self, dpi: u32) -> (u64, u64) {
        let s = px_per_m(dpi);
        let px = |m: f64| (m * s).round().max(1.0) as u64;
        (px(self.width_m), px(self.height_m))
    }
}

/// Pixels per metre at `dpi`.
pub fn px_per_m(dpi: u32) -> f64 {
    f64::from(dpi) / 0.0254
}

/// Checks that `dpi` is within [[`DPI_MIN`], [`DPI_MAX`]].
pub fn check_dpi(dpi: u32) -> Result<()> {
    if (DPI_MIN..=DPI_MAX).contains(&dpi) {
        Ok(())
    } else {
        Err(VisionError::InvalidConfig(format!(
            "dpi {dpi} is outside [{DPI_MIN}, {DPI_MAX}]"
        )))
    }
}

/// The sheet for `pad` (validated first): size and touchdown point.
pub fn sheet(pad: &PadConfig) -> Result<Sheet> {
    Ok(layout(pad)?.sheet)
}

/// Marker `id`'s cells as OpenCV draws them: `n × n` (bits + 2 for the black border), row 0 at
/// the top of the printed marker, `true` = black.
pub fn marker_bits(pad: &PadConfig, id: i32) -> Result<Vec<Vec<bool>>> {
    let dict = pad.dictionary()?;
    let n = dict.marker_size() + 2;
    let mut img = Mat::default();
    aruco::draw_marker(&dict, id, n, &mut img, 1)?;
    if img.rows() != n || img.cols() != n {
        return Err(VisionError::InvalidConfig(format!(
            "draw_marker gave {}x{} cells for id {id}, expected {n}x{n}",
            img.cols(),
            img.rows()
        )));
    }
    let mut rows = Vec::with_capacity(n as usize);
    for r in 0..n {
        let mut row = Vec::with_capacity(n as usize);
        for c in 0..n {
            row.push(*img.at_2d::<u8>(r, c)? < 128);
        }
        rows.push(row);
    }
    Ok(rows)
}

/// The pad as an SVG document in millimetres.
pub fn svg(pad: &PadConfig) -> Result<String> {
    let l = layout(pad)?;
    let (w, h) = (l.sheet.width_m * 1000.0, l.sheet.height_m * 1000.0);
    let mut s = String::new();
    // Writing to a String cannot fail; the results are ignored on purpose.
    let _ = write!(
        s,
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\
         <svg xmlns=\"http://www.w3.org/2000/svg\" version=\"1.1\" width=\"{}mm\" height=\"{}mm\" \
         viewBox=\"0 0 {} {}\">\n<title>{}</title>\n\
         <rect x=\"0\" y=\"0\" width=\"{}\" height=\"{}\" fill=\"#ffffff\"/>\n",
        num(w),
        num(h),
        num(w),
        num(h),
        xml_escape(&l.caption),
        num(w),
        num(h)
    );
    for m in &l.markers {
        let n = m.bits.len();
        let cell = m.side / n as f64;
        let _ = writeln!(
            s,
            "<g id=\"marker-{}\" data-id=\"{}\" data-cells=\"{n}\" data-size-mm=\"{}\" fill=\"#000000\" \
             shape-rendering=\"crispEdges\">",
            m.id,
            m.id,
            num(m.side)
        );
        for (r, row) in m.bits.iter().enumerate() {
            for (c, &black) in row.iter().enumerate() {
                if black {
                    let _ = writeln!(
                        s,
                        "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\"/>",
                        num(m.x + c as f64 * cell),
                        num(m.y + r as f64 * cell),
                        num(cell),
                        num(cell)
                    );
                }
            }
        }
        s.push_str("</g>\n");
    }
    s.push_str("<g id=\"marks\" fill=\"#000000\">\n");
    for r in &l.rects {
        let _ = writeln!(
            s,
            "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\"/>",
            num(r.x),
            num(r.y),
            num(r.w),
            num(r.h)
        );
    }
    for p in &l.polys {
        let pts: Vec<String> = p
            .iter()
            .map(|&(x, y)| format!("{},{}", num(x), num(y)))
            .collect();
        let _ = writeln!(s, "<polygon points=\"{}\"/>", pts.join(" "));
    }
    s.push_str(
        "</g>\n<g id=\"text\" font-family=\"Helvetica, Arial, sans-serif\" fill=\"#000000\">\n",
    );
    for t in &l.texts {
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" font-size=\"{}\"{}>{}</text>",
            num(t.x),
            num(t.y),
            num(t.size),
            if t.centred {
                " text-anchor=\"middle\""
            } else {
                ""
            },
            xml_escape(&t.text)
        );
    }
    s.push_str("</g>\n</svg>\n");
    Ok(s)
}

/// The pad as a one-page PDF 1.4 in millimetres (MediaBox in points).
pub fn pdf(pad: &PadConfig) -> Result<Vec<u8>> {
    let l = layout(pad)?;
    let (w, h) = (l.sheet.width_m * 1000.0, l.sheet.height_m * 1000.0);
    let pt = 72.0 / 25.4;
    if w * pt > PDF_MAX_PT || h * pt > PDF_MAX_PT {
        return Err(VisionError::InvalidConfig(format!(
            "the pad sheet is {} x {} mm, larger than a PDF 1.4 page (200 in = 5080 mm a side); \
             print it as SVG or PNG",
            num(w),
            num(h)
        )));
    }
    // Content in millimetres, y up from the bottom edge.
    let mut c = String::new();
    let _ = writeln!(c, "{} 0 0 {} 0 0 cm\n0 g", num6(pt), num6(pt));
    let rect = |c: &mut String, x: f64, y: f64, rw: f64, rh: f64| {
        let _ = writeln!(
            c,
            "{} {} {} {} re",
            num(x),
            num(h - y - rh),
            num(rw),
            num(rh)
        );
    };
    for m in &l.markers {
        let n = m.bits.len();
        let cell = m.side / n as f64;
        // One rectangle per run of black cells in a row: no seams inside a run.
        for (r, row) in m.bits.iter().enumerate() {
            let mut c0 = 0;
            while c0 < n {
                if !row[c0] {
                    c0 += 1;
                    continue;
                }
                let mut c1 = c0;
                while c1 < n && row[c1] {
                    c1 += 1;
                }
                rect(
                    &mut c,
                    m.x + c0 as f64 * cell,
                    m.y + r as f64 * cell,
                    (c1 - c0) as f64 * cell,
                    cell,
                );
                c0 = c1;
            }
        }
        c.push_str("f\n");
    }
    for r in &l.rects {
        rect(&mut c, r.x, r.y, r.w, r.h);
    }
    c.push_str("f\n");
    for p in &l.polys {
        for (i, &(x, y)) in p.iter().enumerate() {
            let _ = writeln!(
                c,
                "{} {} {}",
                num(x),
                num(h - y),
                if i == 0 { "m" } else { "l" }
            );
        }
        c.push_str("h f\n");
    }
    for t in &l.texts {
        let x = if t.centred {
            t.x - 0.5 * helvetica_width(&t.text, t.size)
        } else {
            t.x
        };
        let _ = writeln!(
            c,
            "BT /F1 {} Tf {} {} Td ({}) Tj ET",
            num(t.size),
            num(x),
            num(h - t.y),
            pdf_escape(&t.text)
        );
    }
    let objects = [
        "<< /Type /Catalog /Pages 2 0 R >>".to_string(),
        "<< /Type /Pages /Kids [3 0 R] /Count 1 >>".to_string(),
        format!(
            "<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {} {}] /Resources << /Font << /F1 5 0 R >> \
             >> /Contents 4 0 R >>",
            num(w * pt),
            num(h * pt)
        ),
        format!("<< /Length {} >>\nstream\n{c}endstream", c.len()),
        "<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica /Encoding /WinAnsiEncoding >>"
            .to_string(),
        format!(
            "<< /Title ({}) /Producer (quadd) >>",
            pdf_escape(&l.caption)
        ),
    ];
    let mut out: Vec<u8> = b"%PDF-1.4\n%\xE2\xE3\xCF\xD3\n".to_vec();
    let mut offsets = Vec::with_capacity(objects.len());
    for (i, o) in objects.iter().enumerate() {
        offsets.push(out.len());
        out.extend_from_slice(format!("{} 0 obj\n{o}\nendobj\n", i + 1).as_bytes());
    }
    let xref = out.len();
    let mut tail = format!("xref\n0 {}\n0000000000 65535 f \n", objects.len() + 1);
    for off in offsets {
        let _ = writeln!(tail, "{off:010} 00000 n ");
    }
    let _ = write!(
        tail,
        "trailer\n<< /Size {} /Root 1 0 R /Info 6 0 R >>\nstartxref\n{xref}\n%%EOF\n",
        objects.len() + 1
    );
    out.extend_from_slice(tail.as_bytes());
    Ok(out)
}

/// The pad as an 8-bit grey image at `dpi` (white 255, black 0); see the module docs for the
/// rounding.
pub fn png(pad: &PadConfig, dpi: u32) -> Result<Mat> {
    check_dpi(dpi)?;
    let l = layout(pad)?;
    let (wp, hp) = l.sheet.png_size_px(dpi);
    if wp * hp > PNG_MAX_PIXELS || wp > i32::MAX as u64 || hp > i32::MAX as u64 {
        return Err(VisionError::InvalidConfig(format!(
            "the pad sheet at {dpi} dpi is {wp} x {hp} px, more than {} Mpx; lower --dpi",
            PNG_MAX_PIXELS >> 20
        )));
    }
    let s = px_per_m(dpi) / 1000.0; // px per mm
    let mut img =
        Mat::new_rows_cols_with_default(hp as i32, wp as i32, cvcore::CV_8UC1, Scalar::all(255.0))?;
    let black = Scalar::all(0.0);
    for m in &l.markers {
        let n = m.bits.len() as i64;
        let side = (m.side * s).round() as i64;
        if side < n {
            return Err(VisionError::InvalidConfig(format!(
                "marker {} is {side} px wide at {dpi} dpi, less than one pixel per cell ({n} cells); \
                 raise --dpi",
                m.id
            )));
        }
        let x0 = (m.x * s).round() as i64;
        let y0 = (m.y * s).round() as i64;
        let edge = |i: i64| (i * side + n / 2).div_euclid(n);
        for (r, row) in m.bits.iter().enumerate() {
            let (ra, rb) = (edge(r as i64), edge(r as i64 + 1));
            for (c, &b) in row.iter().enumerate() {
                if b {
                    let (ca, cb) = (edge(c as i64), edge(c as i64 + 1));
                    fill_px(&mut img, x0 + ca, y0 + ra, cb - ca, rb - ra)?;
                }
            }
        }
    }
    for r in &l.rects {
        let x0 = (r.x * s).round() as i64;
        let y0 = (r.y * s).round() as i64;
        let x1 = ((r.x + r.w) * s).round() as i64;
        let y1 = ((r.y + r.h) * s).round() as i64;
        fill_px(&mut img, x0, y0, (x1 - x0).max(1), (y1 - y0).max(1))?;
    }
    for p in &l.polys {
        // 4 fractional bits: sub-pixel vertex positions.
        let pts: Vector<Point> = p
            .iter()
            .map(|&(x, y)| Point::new((x * s * 16.0).round() as i32, (y * s * 16.0).round() as i32))
            .collect();
        imgproc::fill_convex_poly(&mut img, &pts, black, imgproc::LINE_AA, 4)?;
    }
    for t in &l.texts {
        let face = imgproc::FONT_HERSHEY_SIMPLEX;
        let mut base = 0;
        let unit = imgproc::get_text_size(&t.text, face, 1.0, 1, &mut base)?;
        if unit.width <= 0 || unit.height <= 0 {
            continue;
        }
        // Cap height as Helvetica's (0.72 em), narrowed to the layout's box if need be.
        let size_px = t.size * s;
        let scale = (0.72 * size_px / f64::from(unit.height))
            .min(text_width(&t.text, t.size) * s / f64::from(unit.width));
        let thick = ((0.08 * size_px).round() as i32).max(1);
        let width = f64::from(unit.width) * scale;
        let x = if t.centred {
            t.x * s - 0.5 * width
        } else {
            t.x * s
        };
        imgproc::put_text(
            &mut img,
            &t.text,
            Point::new(x.round() as i32, (t.y * s).round() as i32),
            face,
            scale,
            black,
            thick,
            imgproc::LINE_AA,
            false,
        )?;
    }
    Ok(img)
}

/// The file bytes of `pad` in `format` (`dpi` for PNG only).
pub fn encode(pad: &PadConfig, format: PrintFormat, dpi: u32) -> Result<Vec<u8>> {
    match format {
        PrintFormat::Svg => svg(pad).map(String::into_bytes),
        PrintFormat::Pdf => pdf(pad),
        PrintFormat::Png => {
            let img = png(pad, dpi)?;
            let (pixels, w, h) = crate::image_io::gray_pixels(&img)?;
            let mut buf = Vec::new();
            crate::image_io::encode_png_gray(
                pixels,
                w,
                h,
                crate::image_io::PngCompression::Best,
                &mut buf,
            )?;
            png_with_phys(&buf, dpi)
        }
    }
}

/// Writes `pad` to `path` in the format its extension names, at `dpi` for PNG (default
/// [`DPI_DEFAULT`]; giving a dpi for SVG or PDF is an error, they are resolution-free). The
/// bytes go to a temporary file beside `path`, renamed over it when complete: an interrupted
/// or failed write leaves the earlier file or none. A symbolic link is written through (the
/// file it names is replaced, the link kept); a device or FIFO is written directly.
pub fn write(pad: &PadConfig, path: &Path, dpi: Option<u32>) -> Result<PrintFormat> {
    let format = PrintFormat::from_path(path)?;
    if let Some(d) = dpi {
        check_dpi(d)?;
        if format != PrintFormat::Png {
            return Err(VisionError::InvalidConfig(format!(
                "dpi is for PNG output only; {} is .{} (millimetres, resolution-free)",
                path.display(),
                format.extension()
            )));
        }
    }
    let bytes = encode(pad, format, dpi.unwrap_or(DPI_DEFAULT))?;
    write_atomic(path, &bytes)?;
    Ok(format)
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    quadd_files::write(path, bytes).map_err(|e| VisionError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

// ---------------------------------------------------------------------------------------------
// Layout (sheet millimetres: x right from the left edge, y down from the top edge).

#[derive(Debug, Clone, Copy)]
struct RectMm {
    x: f64,
    y: f64,
    w: f64,
    h: f64,
}

#[derive(Debug, Clone)]
struct MarkerMm {
    id: i32,
    x: f64,
    y: f64,
    side: f64,
    bits: Vec<Vec<bool>>,
}

#[derive(Debug, Clone)]
struct TextMm {
    x: f64,
    /// Baseline.
    y: f64,
    size: f64,
    centred: bool,
    text: String,
}

#[derive(Debug, Clone)]
struct Layout {
    sheet: Sheet,
    markers: Vec<MarkerMm>,
    rects: Vec<RectMm>,
    polys: Vec<Vec<(f64, f64)>>,
    texts: Vec<TextMm>,
    caption: String,
}

/// An axis-aligned box in pad millimetres (x = east, y = north, up).
#[derive(Debug, Clone, Copy)]
struct BoxPad {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
}

impl BoxPad {
    fn overlaps(&self, o: &BoxPad) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }
    fn union(&self, o: &BoxPad) -> BoxPad {
        BoxPad {
            x0: self.x0.min(o.x0),
            y0: self.y0.min(o.y0),
            x1: self.x1.max(o.x1),
            y1: self.y1.max(o.y1),
        }
    }
}

fn text_width(text: &str, size: f64) -> f64 {
    EM_ADVANCE * size * text.chars().count() as f64
}

fn layout(pad: &PadConfig) -> Result<Layout> {
    pad.validate()?;
    let dict_name = format!("{:?}", parse_dictionary(&pad.dictionary)?);
    let dict = pad.dictionary()?;
    let n_cells = f64::from(dict.marker_size() + 2);

    // Squares and quiet zones in pad millimetres.
    let squares: Vec<BoxPad> = pad
        .markers
        .iter()
        .map(|m| {
            let h = 500.0 * m.size_m;
            let (e, n) = (1000.0 * m.center_east_m, 1000.0 * m.center_north_m);
            BoxPad {
                x0: e - h,
                y0: n - h,
                x1: e + h,
                y1: n + h,
            }
        })
        .collect();
    for (i, a) in squares.iter().enumerate() {
        for (j, b) in squares.iter().enumerate().take(i) {
            if a.overlaps(b) {
                return Err(VisionError::InvalidConfig(format!(
                    "pad markers {} and {} overlap; they cannot be printed",
                    pad.markers[j].id, pad.markers[i].id
                )));
            }
        }
    }
    let quiet: Vec<BoxPad> = pad
        .markers
        .iter()
        .zip(&squares)
        .map(|(m, s)| {
            let q = (1000.0 * m.size_m / n_cells).max(QUIET_MIN);
            BoxPad {
                x0: s.x0 - q,
                y0: s.y0 - q,
                x1: s.x1 + q,
                y1: s.y1 + q,
            }
        })
        .collect();

    // Labels: below, above, then beside the quiet zone; first without touching the cross
    // lines, then allowing it (the lines give way to labels).
    let line_band = LINE_W / 2.0 + LINE_CLEAR;
    let on_lines = |b: &BoxPad| {
        (b.y0 < line_band && b.y1 > -line_band) || (b.x0 < line_band && b.x1 > -line_band)
    };
    let mut labels: Vec<(BoxPad, String)> = Vec::new();
    let mut unlabelled = Vec::new();
    for (i, m) in pad.markers.iter().enumerate() {
        let text = format!("id {}, {} mm", m.id, num1(1000.0 * m.size_m));
        let (w, h) = (text_width(&text, LABEL_SIZE), 1.2 * LABEL_SIZE);
        let (s, q) = (&squares[i], &quiet[i]);
        let ymid = 0.5 * (s.y0 + s.y1);
        let (below, above) = (q.y0 - LABEL_GAP - h, q.y1 + LABEL_GAP);
        // Left- or right-aligned with the square, or either side of the vertical cross line
        // when that still lies under the square.
        let mut xs = vec![s.x0, s.x1 - w];
        xs.extend(
            [line_band, -line_band - w]
                .into_iter()
                .filter(|&x| x < s.x1 && x + w > s.x0),
        );
        let mut candidates: Vec<(f64, f64)> = Vec::new();
        for y in [below, above] {
            candidates.extend(xs.iter().map(|&x| (x, y)));
        }
        candidates.push((q.x1 + LABEL_GAP, ymid - 0.5 * h));
        candidates.push((q.x0 - LABEL_GAP - w, ymid - 0.5 * h));
        let free = |b: &BoxPad, strict: bool| {
            quiet.iter().all(|o| !o.overlaps(b))
                && labels.iter().all(|(o, _)| !o.overlaps(b))
                && !(strict && on_lines(b))
        };
        let place = [true, false].iter().find_map(|&strict| {
            candidates.iter().find_map(|&(x, y)| {
                let b = BoxPad {
                    x0: x,
                    y0: y,
                    x1: x + w,
                    y1: y + h,
                };
                free(&b, strict).then_some(b)
            })
        });
        match place {
            Some(b) => labels.push((b, text)),
            None => unlabelled.push(m.id),
        }
    }

    // Content: quiet zones, labels and the cross arms around the origin.
    let mut content = BoxPad {
        x0: -CROSS_ARM,
        y0: -CROSS_ARM,
        x1: CROSS_ARM,
        y1: CROSS_ARM,
    };
    for b in quiet.iter().chain(labels.iter().map(|(b, _)| b)) {
        content = content.union(b);
    }

    let caption = format!(
        "quadd pad: {dict_name}, {} marker{}{} - print at 100 % (actual size, no fit to page); \
         the bar must measure 100 mm",
        pad.markers.len(),
        if pad.markers.len() == 1 { "" } else { "s" },
        if unlabelled.is_empty() {
            String::new()
        } else {
            let ids: Vec<String> = unlabelled.iter().map(ToString::to_string).collect();
            format!(" (unlabelled ids {})", ids.join(" "))
        }
    );
    let north_label = "pad north";
    let strip_w = (BAR + 20.0 + 4.0 + text_width(north_label, TEXT_SIZE))
        .max(text_width(&caption, TEXT_SIZE));
    let content_w = content.x1 - content.x0;
    let inner_w = content_w.max(strip_w);
    let width = inner_w + 2.0 * MARGIN;
    let left = MARGIN + 0.5 * (inner_w - content_w); // sheet x of content.x0
    let top = MARGIN; // sheet y of content.y1
    let content_bottom = top + (content.y1 - content.y0);
    let strip_top = content_bottom + STRIP_GAP;
    let height = strip_top + STRIP_ROW + CAPTION_ROW + MARGIN;
    let sx = |x: f64| left + (x - content.x0);
    let sy = |y: f64| top + (content.y1 - y);
    let origin = (sx(0.0), sy(0.0));

    let mut markers = Vec::with_capacity(pad.markers.len());
    for (m, s) in pad.markers.iter().zip(&squares) {
        markers.push(MarkerMm {
            id: m.id,
            x: sx(s.x0),
            y: sy(s.y1),
            side: 1000.0 * m.size_m,
            bits: marker_bits(pad, m.id)?,
        });
    }

    // The cross: the two lines through the origin, minus quiet zones and labels.
    let keep_out: Vec<BoxPad> = quiet
        .iter()
        .copied()
        .chain(labels.iter().map(|(b, _)| BoxPad {
            x0: b.x0 - LINE_CLEAR,
            y0: b.y0 - LINE_CLEAR,
            x1: b.x1 + LINE_CLEAR,
            y1: b.y1 + LINE_CLEAR,
        }))
        .collect();
    let half = LINE_W / 2.0;
    let mut rects = Vec::new();
    // Horizontal (pad east) line, pad x from the left inset to the right inset.
    let x_lo = content.x0 - (left - CROSS_INSET);
    let x_hi = x_lo + width - 2.0 * CROSS_INSET;
    let cuts_h: Vec<(f64, f64)> = keep_out
        .iter()
        .filter(|b| b.y0 < half && b.y1 > -half)
        .map(|b| (b.x0, b.x1))
        .collect();
    for (a, b) in subtract((x_lo, x_hi), cuts_h) {
        rects.push(RectMm {
            x: sx(a),
            y: origin.1 - half,
            w: b - a,
            h: LINE_W,
        });
    }
    // Vertical (pad north) line, from the content's bottom to the top inset.
    let y_lo = content.y0;
    let y_hi = content.y1 + top - CROSS_INSET;
    let cuts_v: Vec<(f64, f64)> = keep_out
        .iter()
        .filter(|b| b.x0 < half && b.x1 > -half)
        .map(|b| (b.y0, b.y1))
        .collect();
    for (a, b) in subtract((y_lo, y_hi), cuts_v) {
        rects.push(RectMm {
            x: origin.0 - half,
            y: sy(b),
            w: LINE_W,
            h: b - a,
        });
    }

    let mut texts: Vec<TextMm> = labels
        .iter()
        .map(|(b, t)| TextMm {
            x: sx(b.x0),
            y: sy(b.y0) - 0.25 * LABEL_SIZE,
            size: LABEL_SIZE,
            centred: false,
            text: t.clone(),
        })
        .collect();

    // Strip: scale bar (left), north arrow (right of it), caption below.
    let bar_x = MARGIN;
    let bar_y = strip_top + 5.0;
    rects.push(RectMm {
        x: bar_x,
        y: bar_y,
        w: BAR,
        h: 2.0,
    });
    for tx in [bar_x, bar_x + BAR - LINE_W] {
        rects.push(RectMm {
            x: tx,
            y: bar_y - 2.0,
            w: LINE_W,
            h: 6.0,
        });
    }
    texts.push(TextMm {
        x: bar_x + 0.5 * BAR,
        y: bar_y + 2.0 + 6.0,
        size: TEXT_SIZE,
        centred: true,
        text: "100 mm (10 cm)".into(),
    });
    let ax = bar_x + BAR + 14.0;
    let (tip, head, foot) = (strip_top, strip_top + 5.0, strip_top + STRIP_ROW - 2.0);
    rects.push(RectMm {
        x: ax - 0.5,
        y: head - 0.01,
        w: 1.0,
        h: foot - head,
    });
    let polys = vec![vec![(ax, tip), (ax + 2.5, head), (ax - 2.5, head)]];
    texts.push(TextMm {
        x: ax + 4.0,
        y: head + TEXT_SIZE,
        size: TEXT_SIZE,
        centred: false,
        text: north_label.into(),
    });
    texts.push(TextMm {
        x: MARGIN,
        y: strip_top + STRIP_ROW + 0.5 * CAPTION_ROW + 0.35 * TEXT_SIZE,
        size: TEXT_SIZE,
        centred: false,
        text: caption.clone(),
    });

    Ok(Layout {
        sheet: Sheet {
            width_m: width / 1000.0,
            height_m: height / 1000.0,
            origin_x_m: origin.0 / 1000.0,
            origin_y_m: origin.1 / 1000.0,
        },
        markers,
        rects,
        polys,
        texts,
        caption,
    })
}

/// `span` minus the `cuts` intervals, pieces shorter than [`MIN_SEGMENT`] dropped.
fn subtract(span: (f64, f64), mut cuts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = Vec::new();
    let mut at = span.0;
    for (a, b) in cuts {
        if a > at {
            out.push((at, a.min(span.1)));
        }
        at = at.max(b);
    }
    if at < span.1 {
        out.push((at, span.1));
    }
    out.retain(|(a, b)| b - a >= MIN_SEGMENT);
    out
}

fn fill_px(img: &mut Mat, x: i64, y: i64, w: i64, h: i64) -> Result<()> {
    let (cols, rows) = (i64::from(img.cols()), i64::from(img.rows()));
    let (x0, y0) = (x.clamp(0, cols), y.clamp(0, rows));
    let (x1, y1) = ((x + w).clamp(0, cols), (y + h).clamp(0, rows));
    if x1 > x0 && y1 > y0 {
        // In range of i32: clamped to the image size.
        let r = Rect::new(x0 as i32, y0 as i32, (x1 - x0) as i32, (y1 - y0) as i32);
        imgproc::rectangle(
            img,
            r,
            Scalar::all(0.0),
            imgproc::FILLED,
            imgproc::LINE_8,
            0,
        )?;
    }
    Ok(())
}

/// Inserts a `pHYs` chunk (pixels per metre at `dpi`) after the PNG header chunk.
fn png_with_phys(png: &[u8], dpi: u32) -> Result<Vec<u8>> {
    // Signature (8) + IHDR (4 length + 4 type + 13 data + 4 CRC).
    const IHDR_END: usize = 8 + 25;
    if png.len() < IHDR_END || &png[12..16] != b"IHDR" {
        return Err(VisionError::InvalidConfig(
            "the encoded PNG does not start with IHDR".into(),
        ));
    }
    let ppm = px_per_m(dpi).round() as u32;
    let mut chunk = Vec::with_capacity(21);
    chunk.extend_from_slice(&9u32.to_be_bytes());
    chunk.extend_from_slice(b"pHYs");
    chunk.extend_from_slice(&ppm.to_be_bytes());
    chunk.extend_from_slice(&ppm.to_be_bytes());
    chunk.push(1); // unit: metre
    let crc = crc32(&chunk[4..]);
    chunk.extend_from_slice(&crc.to_be_bytes());
    let mut out = Vec::with_capacity(png.len() + chunk.len());
    out.extend_from_slice(&png[..IHDR_END]);
    out.extend_from_slice(&chunk);
    out.extend_from_slice(&png[IHDR_END..]);
    Ok(out)
}

/// CRC-32 (ISO-HDLC, PNG's), bitwise.
fn crc32(data: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in data {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 == 1 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// Helvetica advance widths (AFM, 1/1000 em) of the printable ASCII characters, for centring
/// PDF text.
const HELVETICA: [u16; 95] = [
    278, 278, 355, 556, 556, 889, 667, 191, 333, 333, 389, 584, 278, 333, 278, 278, 556, 556, 556,
    556, 556, 556, 556, 556, 556, 556, 278, 278, 584, 584, 584, 556, 1015, 667, 667, 722, 722, 667,
    611, 778, 722, 278, 500, 667, 556, 833, 722, 778, 667, 778, 722, 667, 611, 722, 667, 944, 667,
    667, 611, 278, 278, 278, 469, 556, 333, 556, 556, 500, 556, 556, 278, 556, 556, 222, 222, 500,
    222, 833, 556, 556, 556, 556, 333, 500, 278, 556, 500, 722, 500, 500, 500, 334, 260, 334, 584,
];

fn helvetica_width(text: &str, size: f64) -> f64 {
    let units: u32 = text
        .chars()
        .map(|c| {
            let i = (c as u32).wrapping_sub(32) as usize;
            u32::from(HELVETICA.get(i).copied().unwrap_or(556))
        })
        .sum();
    f64::from(units) / 1000.0 * size
}

fn pdf_escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '(' | ')' | '\\' => {
                o.push('\\');
                o.push(c);
            }
            ' '..='~' => o.push(c),
            _ => o.push('?'),
        }
    }
    o
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A number with up to 4 decimals, trailing zeros trimmed (0.1 µm in mm).
fn num(v: f64) -> String {
    trim(&format!("{v:.4}"))
}

fn num6(v: f64) -> String {
    trim(&format!("{v:.6}"))
}

fn num1(v: f64) -> String {
    trim(&format!("{v:.1}"))
}

fn trim(s: &str) -> String {
    let t = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    };
    if t == "-0" { "0".into() } else { t.into() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_of_iend_is_pngs() {
        assert_eq!(crc32(b"IEND"), 0xAE42_6082);
    }

    #[test]
    fn interval_subtraction() {
        assert_eq!(
            subtract(
                (0.0, 100.0),
                vec![
                    (20.0, 30.0),
                    (-10.0, 10.0),
                    (25.0, 40.0),
                    (98.0, 120.0),
                    (41.0, 50.0)
                ]
            ),
            vec![(10.0, 20.0), (50.0, 98.0)],
            "the 1 mm piece 40..41 is dropped"
        );
        assert_eq!(subtract((0.0, 1.0), vec![(-1.0, 2.0)]), vec![]);
    }

    #[test]
    fn numbers_are_short() {
        assert_eq!(num(1.0), "1");
        assert_eq!(num(-0.00001), "0");
        assert_eq!(num(2.54), "2.54");
        assert_eq!(num1(80.0), "80");
    }
}

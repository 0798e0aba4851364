//! The printable pad (`quadd_vision::pad_print`): the PNG read back by OpenCV's own ArUco
//! detector (every id, side lengths and centres relative to the printed cross), the SVG's size
//! and marker cells against OpenCV's bit list, the PDF's page size and cross-reference table,
//! and the file writing rules.

use opencv::aruco::{self, DetectorParameters};
use opencv::core::{Mat, Point2f, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;
use quadd_vision::VisionError;
use quadd_vision::pad::{PadConfig, PadMarker};
use quadd_vision::pad_print::{
    self, DPI_DEFAULT, PrintFormat, Sheet, marker_bits, px_per_m, sheet,
};
use std::os::unix::fs::FileTypeExt as _;

fn marker(id: i32, size_m: f64, north: f64, east: f64) -> PadMarker {
    PadMarker {
        id,
        size_m,
        center_north_m: north,
        center_east_m: east,
    }
}

/// Two 5X5_100 markers, ids 3 and 17, neither at the origin.
fn pad_5x5() -> PadConfig {
    PadConfig {
        dictionary: "DICT_5X5_100".into(),
        markers: vec![marker(3, 0.06, 0.05, -0.04), marker(17, 0.04, -0.03, 0.06)],
    }
}

/// One AprilTag 36h11 marker off the origin, one at it.
fn pad_april() -> PadConfig {
    PadConfig {
        dictionary: "APRILTAG_36h11".into(),
        markers: vec![marker(5, 0.05, 0.0, 0.0), marker(586, 0.07, 0.0, 0.1)],
    }
}

/// `detect_markers` with sub-pixel corners: (id, corners in ArUco order).
fn detect(img: &Mat, pad: &PadConfig) -> Vec<(i32, [Point2f; 4])> {
    let dict = pad.dictionary().expect("dictionary");
    let mut params = DetectorParameters::create().expect("params");
    params.set_corner_refinement_method(aruco::CORNER_REFINE_SUBPIX);
    let mut corners = Vector::<Vector<Point2f>>::new();
    let mut ids = Vector::<i32>::new();
    let mut rejected = Vector::<Vector<Point2f>>::new();
    aruco::detect_markers(img, &dict, &mut corners, &mut ids, &params, &mut rejected)
        .expect("detect");
    ids.iter()
        .zip(corners.iter())
        .map(|(id, c)| {
            let c = c.to_vec();
            (id, [c[0], c[1], c[2], c[3]])
        })
        .collect()
}

/// Centre of the black run crossing the scan line `at` (pixels along the scan), searching
/// `lo..hi`; `row` scans along a row (x varies), else along a column.
fn run_centre(img: &Mat, row: bool, at: i32, lo: i32, hi: i32) -> f64 {
    let mut black = Vec::new();
    for i in lo.max(0)..hi {
        let v = if row {
            *img.at_2d::<u8>(at, i).expect("pixel")
        } else {
            *img.at_2d::<u8>(i, at).expect("pixel")
        };
        if v < 128 {
            black.push(i);
        }
    }
    assert!(!black.is_empty(), "no line found");
    let (a, b) = (black[0], black[black.len() - 1]);
    assert_eq!(b - a + 1, black.len() as i32, "one run");
    // Pixel-centre convention: the run [a, b] spans a − ½ … b + ½.
    0.5 * f64::from(a + b)
}

/// Renders `pad` at `dpi`, finds the cross in the margins and every marker, and checks sides,
/// centres and orientation.
fn check_png(pad: &PadConfig, dpi: u32) {
    let sh = sheet(pad).expect("sheet");
    let img = pad_print::png(pad, dpi).expect("png");
    let ppm = px_per_m(dpi);
    let (w, h) = sh.png_size_px(dpi);
    assert_eq!((img.cols() as u64, img.rows() as u64), (w, h), "{dpi} dpi");
    assert_eq!(
        w,
        (sh.width_m * ppm).round() as u64,
        "width = sheet width × dpi / 0.0254"
    );

    // The cross, from the image alone: the horizontal arm crosses the left margin at 5 mm
    // from the edge, the vertical arm the top margin.
    let (ox_expect, oy_expect) = (sh.origin_x_m * ppm - 0.5, sh.origin_y_m * ppm - 0.5);
    let at5 = (0.005 * ppm).round() as i32;
    let win = (0.005 * ppm) as i32;
    let oy = run_centre(
        &img,
        false,
        at5,
        oy_expect as i32 - win,
        oy_expect as i32 + win,
    );
    let ox = run_centre(
        &img,
        true,
        at5,
        ox_expect as i32 - win,
        ox_expect as i32 + win,
    );
    assert!(
        (ox - ox_expect).abs() <= 1.0 && (oy - oy_expect).abs() <= 1.0,
        "cross at ({ox}, {oy}), layout says ({ox_expect}, {oy_expect})"
    );

    let found = detect(&img, pad);
    for m in &pad.markers {
        let hits: Vec<_> = found.iter().filter(|(id, _)| *id == m.id).collect();
        assert_eq!(hits.len(), 1, "id {} at {dpi} dpi: found {found:?}", m.id);
        let c = hits[0].1;
        let side = m.size_m * ppm;
        for k in 0..4 {
            let (a, b) = (c[k], c[(k + 1) % 4]);
            let len = f64::from((a.x - b.x).hypot(a.y - b.y));
            assert!(
                (len - side).abs() <= 1.0,
                "id {} side {k} is {len:.2} px at {dpi} dpi, expected {side:.2}",
                m.id
            );
        }
        let cx = c.iter().map(|p| f64::from(p.x)).sum::<f64>() / 4.0;
        let cy = c.iter().map(|p| f64::from(p.y)).sum::<f64>() / 4.0;
        let (dx, dy) = (cx - ox, cy - oy);
        let (ex, ey) = (m.center_east_m * ppm, -m.center_north_m * ppm);
        assert!(
            (dx - ex).abs() <= 1.0 && (dy - ey).abs() <= 1.0,
            "id {} centre is ({dx:.2}, {dy:.2}) px from the cross at {dpi} dpi, expected ({ex:.2}, {ey:.2})",
            m.id
        );
        // ArUco's first corner is the marker's top-left: printed up = sheet up = pad north.
        assert!(
            c[0].x < cx as f32 && c[0].y < cy as f32 && c[1].x > cx as f32 && c[1].y < cy as f32,
            "id {} is not upright: {c:?}",
            m.id
        );
    }
}

#[test]
fn default_pad_png_is_detected_at_its_printed_size() {
    for dpi in [72, 100] {
        check_png(&PadConfig::default(), dpi);
    }
}

#[test]
fn custom_pads_png_are_detected_at_their_printed_size() {
    for dpi in [150, 300, 451] {
        check_png(&pad_5x5(), dpi);
    }
    for dpi in [120, 300] {
        check_png(&pad_april(), dpi);
    }
}

#[test]
fn sheet_holds_the_markers_with_their_quiet_zone_and_the_scale_bar() {
    for pad in [PadConfig::default(), pad_5x5(), pad_april()] {
        let sh = sheet(&pad).expect("sheet");
        // At least the 10 cm bar plus the margins wide.
        assert!(
            sh.width_m >= 0.100 + 2.0 * pad_print::OUTER_MARGIN_M,
            "{sh:?}"
        );
        let cells = f64::from(pad.dictionary().expect("dict").marker_size() + 2);
        for m in &pad.markers {
            let (x, y) = sh.to_sheet(m.center_north_m, m.center_east_m);
            let q = (m.size_m / cells).max(pad_print::QUIET_ZONE_MIN_M);
            let reach = 0.5 * m.size_m + q + pad_print::OUTER_MARGIN_M - 1e-12;
            assert!(
                x >= reach && sh.width_m - x >= reach && y >= reach,
                "id {} too close to an edge: {sh:?}",
                m.id
            );
            // Below every marker: at least the scale bar's strip.
            assert!(sh.height_m - y >= reach + 0.02, "id {}: {sh:?}", m.id);
        }
    }
    // The default pad: 32 cm marker with its 53 mm quiet zone each side, 10 mm margins.
    let sh = sheet(&PadConfig::default()).expect("sheet");
    let q0 = 0.32 / 6.0;
    assert!(
        (sh.width_m - (0.32 + 2.0 * q0 + 0.02)).abs() < 1e-9,
        "{sh:?}"
    );
    assert!((sh.origin_x_m - 0.5 * sh.width_m).abs() < 1e-9, "{sh:?}");
}

fn attr(tag: &str, name: &str) -> f64 {
    let key = format!(" {name}=\"");
    let i = tag.find(&key).expect(name) + key.len();
    let j = tag[i..].find('"').expect("closing quote") + i;
    tag[i..j].trim_end_matches("mm").parse().expect("number")
}

#[test]
fn svg_is_in_millimetres_and_its_cells_are_opencvs_bits() {
    for pad in [pad_5x5(), pad_april(), PadConfig::default()] {
        let sh = sheet(&pad).expect("sheet");
        let svg = pad_print::svg(&pad).expect("svg");
        let head = &svg[svg.find("<svg").expect("svg tag")..];
        let head = &head[..head.find('>').expect("end")];
        assert!(head.contains("mm\" height=\""), "{head}");
        assert!((attr(head, "width") - sh.width_m * 1000.0).abs() < 1e-3);
        assert!((attr(head, "height") - sh.height_m * 1000.0).abs() < 1e-3);
        let vb = head.split("viewBox=\"").nth(1).expect("viewBox");
        let vb: Vec<f64> = vb[..vb.find('"').expect("quote")]
            .split(' ')
            .map(|v| v.parse().expect("number"))
            .collect();
        assert_eq!(vb.len(), 4);
        assert!(vb[0] == 0.0 && vb[1] == 0.0);
        assert!((vb[2] - sh.width_m * 1000.0).abs() < 1e-3);
        assert!((vb[3] - sh.height_m * 1000.0).abs() < 1e-3);

        for m in &pad.markers {
            let bits = marker_bits(&pad, m.id).expect("bits");
            let n = bits.len();
            let group = svg
                .split(&format!("<g id=\"marker-{}\"", m.id))
                .nth(1)
                .expect("marker group");
            let group = &group[..group.find("</g>").expect("group end")];
            let (cx, cy) = sh.to_sheet(m.center_north_m, m.center_east_m);
            let (x0, y0) = (
                (cx - 0.5 * m.size_m) * 1000.0,
                (cy - 0.5 * m.size_m) * 1000.0,
            );
            let cell = m.size_m * 1000.0 / n as f64;
            let mut seen = vec![vec![false; n]; n];
            let mut count = 0;
            for tag in group.split("<rect").skip(1) {
                let (x, y) = (attr(tag, "x"), attr(tag, "y"));
                assert!((attr(tag, "width") - cell).abs() < 1e-3);
                assert!((attr(tag, "height") - cell).abs() < 1e-3);
                let (c, r) = ((x - x0) / cell, (y - y0) / cell);
                assert!(
                    (c - c.round()).abs() < 1e-3 && (r - r.round()).abs() < 1e-3,
                    "id {}: rect at cell ({c}, {r})",
                    m.id
                );
                let (c, r) = (c.round() as usize, r.round() as usize);
                assert!(
                    bits[r][c],
                    "id {}: cell ({r}, {c}) is white in OpenCV",
                    m.id
                );
                assert!(!seen[r][c], "cell drawn twice");
                seen[r][c] = true;
                count += 1;
            }
            let black = bits.iter().flatten().filter(|&&b| b).count();
            assert_eq!(count, black, "id {}: one rect per black cell", m.id);
            // The border is black, the bits are not all black.
            assert!(bits[0].iter().all(|&b| b) && bits[n - 1].iter().all(|&b| b));
            assert!(black < n * n);
        }
    }
}

#[test]
fn marker_bits_are_draw_markers_pixels() {
    let pad = pad_5x5();
    let dict = pad.dictionary().expect("dict");
    let bits = marker_bits(&pad, 17).expect("bits");
    assert_eq!(bits.len(), 7);
    let mut big = Mat::default();
    aruco::draw_marker(&dict, 17, 70, &mut big, 1).expect("draw");
    for (r, row) in bits.iter().enumerate() {
        for (c, &b) in row.iter().enumerate() {
            let v = *big
                .at_2d::<u8>(r as i32 * 10 + 5, c as i32 * 10 + 5)
                .expect("px");
            assert_eq!(b, v < 128, "cell ({r}, {c})");
        }
    }
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

#[test]
fn pdf_page_is_the_sheet_and_its_xref_points_at_the_objects() {
    for pad in [PadConfig::default(), pad_april()] {
        let sh = sheet(&pad).expect("sheet");
        let pdf = pad_print::pdf(&pad).expect("pdf");
        assert!(pdf.starts_with(b"%PDF-1.4\n"));
        assert!(pdf.ends_with(b"%%EOF\n"));
        // Byte for byte (the binary comment's bytes as '?'), so offsets agree.
        let text: String = pdf
            .iter()
            .map(|&b| if b.is_ascii() { char::from(b) } else { '?' })
            .collect();
        let mb = text.split("/MediaBox [").nth(1).expect("MediaBox");
        let mb: Vec<f64> = mb[..mb.find(']').expect("]")]
            .split(' ')
            .map(|v| v.parse().expect("number"))
            .collect();
        let pt = 72.0 / 0.0254;
        assert_eq!(&mb[..2], &[0.0, 0.0]);
        assert!((mb[2] - sh.width_m * pt).abs() < 1e-3, "{mb:?} vs {sh:?}");
        assert!((mb[3] - sh.height_m * pt).abs() < 1e-3, "{mb:?} vs {sh:?}");

        // startxref → "xref", then one 20-byte entry per object pointing at "N 0 obj".
        let sx = text.rfind("startxref\n").expect("startxref") + "startxref\n".len();
        let xref: usize = text[sx..]
            .lines()
            .next()
            .expect("offset")
            .parse()
            .expect("n");
        assert_eq!(&pdf[xref..xref + 5], b"xref\n");
        let mut lines = text[xref + 5..].lines();
        let sub: Vec<usize> = lines
            .next()
            .expect("subsection")
            .split(' ')
            .map(|v| v.parse().expect("n"))
            .collect();
        assert_eq!(sub[0], 0);
        let entries = &pdf[xref + 5 + format!("0 {}\n", sub[1]).len()..];
        assert_eq!(&entries[..20], b"0000000000 65535 f \n");
        for i in 1..sub[1] {
            let e = &entries[20 * i..20 * i + 20];
            assert_eq!(&e[10..], b" 00000 n \n", "entry {i}");
            let off: usize = std::str::from_utf8(&e[..10])
                .expect("ascii")
                .parse()
                .expect("offset");
            let head = format!("{i} 0 obj\n");
            assert_eq!(&pdf[off..off + head.len()], head.as_bytes(), "object {i}");
        }
        assert!(text.contains(&format!("/Size {}", sub[1])));
        // The content stream's /Length is its byte count.
        let s = find(&pdf, b"/Length ").expect("Length") + 8;
        let len: usize = text[s..].split(' ').next().expect("n").parse().expect("n");
        let start = find(&pdf, b"stream\n").expect("stream") + 7;
        assert_eq!(&pdf[start + len..start + len + 9], b"endstream");
        assert!(text.contains("/BaseFont /Helvetica"));
    }
}

fn tmpdir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("quadd-pad-print-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

#[test]
fn files_are_written_whole_in_the_extensions_format() {
    let dir = tmpdir("write");
    let pad = pad_5x5();
    // PNG round trip through OpenCV, with the physical resolution recorded.
    let out = dir.join("pad.PNG");
    assert_eq!(
        pad_print::write(&pad, &out, Some(200)).expect("png"),
        PrintFormat::Png
    );
    let back = imgcodecs::imread(out.to_str().expect("utf8"), imgcodecs::IMREAD_UNCHANGED)
        .expect("imread");
    let img = pad_print::png(&pad, 200).expect("png");
    assert_eq!((back.cols(), back.rows()), (img.cols(), img.rows()));
    let mut diff = Mat::default();
    opencv::core::absdiff(&back, &img, &mut diff).expect("absdiff");
    assert_eq!(opencv::core::count_non_zero(&diff).expect("count"), 0);
    let bytes = std::fs::read(&out).expect("read");
    let phys = find(&bytes, b"pHYs").expect("pHYs chunk");
    let ppm = u32::from_be_bytes(bytes[phys + 4..phys + 8].try_into().expect("4"));
    assert_eq!(ppm, 7874, "200 dpi in pixels per metre");
    // The default dpi.
    let out = dir.join("default.png");
    pad_print::write(&pad, &out, None).expect("png");
    let back = imgcodecs::imread(out.to_str().expect("utf8"), imgcodecs::IMREAD_GRAYSCALE)
        .expect("imread");
    let (w, h) = sheet(&pad).expect("sheet").png_size_px(DPI_DEFAULT);
    assert_eq!((back.cols() as u64, back.rows() as u64), (w, h));
    // SVG and PDF replace an earlier file.
    let svg = dir.join("pad.svg");
    std::fs::write(&svg, "old").expect("old");
    pad_print::write(&pad, &svg, None).expect("svg");
    assert_eq!(
        std::fs::read_to_string(&svg).expect("svg"),
        pad_print::svg(&pad).expect("svg")
    );
    let pdf = dir.join("pad.pdf");
    pad_print::write(&pad, &pdf, None).expect("pdf");
    assert_eq!(
        std::fs::read(&pdf).expect("pdf"),
        pad_print::pdf(&pad).expect("pdf")
    );

    // Refusals leave nothing behind and the earlier file untouched.
    for (path, dpi, what) in [
        (dir.join("pad.jpg"), None, ".svg, .pdf or .png"),
        (dir.join("pad"), None, "no extension"),
        (dir.join("x.png"), Some(71), "outside [72, 2400]"),
        (dir.join("x.png"), Some(2401), "outside [72, 2400]"),
        (svg.clone(), Some(300), "PNG output only"),
    ] {
        let e = pad_print::write(&pad, &path, dpi).expect_err("refused");
        assert!(
            matches!(&e, VisionError::InvalidConfig(m) if m.contains(what)),
            "{}: {e}",
            path.display()
        );
    }
    assert_eq!(
        std::fs::read_to_string(&svg).expect("svg"),
        pad_print::svg(&pad).expect("svg")
    );
    let e = pad_print::write(&pad, &dir.join("missing/pad.svg"), None).expect_err("no folder");
    assert!(matches!(e, VisionError::Io { .. }), "{e}");
    let e = pad_print::write(&pad, &dir, None).expect_err("a folder");
    assert!(
        matches!(e, VisionError::InvalidConfig(_) | VisionError::Io { .. }),
        "{e}"
    );
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .expect("dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        ["default.png", "pad.PNG", "pad.pdf", "pad.svg"],
        "no temporary files"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn links_are_written_through_and_fifos_directly() {
    let dir = tmpdir("links");
    let pad = pad_5x5();
    let target = dir.join("real.svg");
    std::fs::write(&target, "old").expect("old");
    let link = dir.join("link.svg");
    std::os::unix::fs::symlink(&target, &link).expect("symlink");
    pad_print::write(&pad, &link, None).expect("through the link");
    assert!(
        std::fs::symlink_metadata(&link)
            .expect("link")
            .file_type()
            .is_symlink()
    );
    let svg = pad_print::svg(&pad).expect("svg");
    assert_eq!(std::fs::read_to_string(&target).expect("target"), svg);
    // A FIFO stays a FIFO and its reader gets the whole document.
    let fifo = dir.join("pipe.svg");
    let made = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo");
    assert!(made.success());
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read_to_string(fifo).expect("read fifo"))
    };
    pad_print::write(&pad, &fifo, None).expect("into the fifo");
    assert_eq!(reader.join().expect("reader"), svg);
    assert!(
        std::fs::metadata(&fifo)
            .expect("fifo")
            .file_type()
            .is_fifo()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_pads_are_refused() {
    let mut pad = pad_5x5();
    pad.markers[1] = marker(17, 0.04, 0.05, -0.02); // overlaps id 3
    let e = pad_print::sheet(&pad).expect_err("overlap");
    assert!(e.to_string().contains("overlap"), "{e}");
    let mut pad = pad_5x5();
    pad.dictionary = "4X4_51".into();
    assert!(matches!(
        pad_print::svg(&pad),
        Err(VisionError::UnknownDictionary(_))
    ));
    // A marker too small for one pixel per cell at 72 dpi.
    let pad = PadConfig::single(1, 0.001);
    let e = pad_print::png(&pad, 72).expect_err("too small");
    assert!(e.to_string().contains("raise --dpi"), "{e}");
    // A huge PNG is refused before allocating it.
    let pad = PadConfig::single(1, 3.0);
    let e = pad_print::png(&pad, 2400).expect_err("too large");
    assert!(e.to_string().contains("lower --dpi"), "{e}");
    // Sheet helpers.
    let sh = Sheet {
        width_m: 0.1,
        height_m: 0.2,
        origin_x_m: 0.05,
        origin_y_m: 0.1,
    };
    let (x, y) = sh.to_sheet(0.01, 0.02);
    assert!(
        (x - 0.07).abs() < 1e-15 && (y - 0.09).abs() < 1e-15,
        "{x} {y}"
    );
    assert_eq!(sh.png_size_px(254), (1000, 2000));
}

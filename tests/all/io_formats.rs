//! File formats of `dmio::io`: images (PNG/JPEG, 8/16-bit, gray/RGB/RGBA) to `[1, 3, H, W]` in
//! 0..255; PFM (Middlebury convention, both byte orders, `Pf`/`PF`, strict header and byte
//! count, NaN/inf kept); KITTI 16-bit and 8-bit PNG ground truth; masks; the Turbo colour map;
//! atomic writes.

use dmio::io::colormap::{colorize, turbo, value_range, write_color_png};
use dmio::io::image::{write_gray16_png, write_rgb_png};
use dmio::io::pfm::{decode_pfm, encode_pfm};
use dmio::io::{
    check_output_path, read_disparity, read_image, read_mask, read_pfm, write_atomic,
    write_kitti_png, write_pfm, GtFormat,
};
use dmio::tensor::Tensor;
use std::path::Path;

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

// ---- images ------------------------------------------------------------------------------

#[test]
fn eight_bit_rgb_rgba_gray_and_gray_alpha_pngs() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    // 3 wide, 2 tall; pixel (x, y) has R = 10x + y, G = 100 + x, B = 200 + y.
    let rgb = image::RgbImage::from_fn(3, 2, |x, y| {
        image::Rgb([(10 * x + y) as u8, (100 + x) as u8, (200 + y) as u8])
    });
    rgb.save(p("rgb.png")).unwrap();
    let rgba = image::RgbaImage::from_fn(3, 2, |x, y| {
        let c = rgb.get_pixel(x, y).0;
        image::Rgba([c[0], c[1], c[2], 7])
    });
    rgba.save(p("rgba.png")).unwrap();
    let want: Vec<f32> = (0..3)
        .flat_map(|c| {
            (0..2).flat_map(move |y| (0..3).map(move |x| [10 * x + y, 100 + x, 200 + y][c] as f32))
        })
        .collect();
    for name in ["rgb.png", "rgba.png"] {
        let t = read_image(&p(name)).unwrap();
        assert_eq!(t.shape(), &[1, 3, 2, 3], "{name}");
        assert_eq!(t.data(), want.as_slice(), "{name}");
    }
    let gray = image::GrayImage::from_fn(3, 2, |x, y| image::Luma([(40 * x + y) as u8]));
    gray.save(p("gray.png")).unwrap();
    image::GrayAlphaImage::from_fn(3, 2, |x, y| image::LumaA([(40 * x + y) as u8, 0]))
        .save(p("graya.png"))
        .unwrap();
    for name in ["gray.png", "graya.png"] {
        let t = read_image(&p(name)).unwrap();
        assert_eq!(t.shape(), &[1, 3, 2, 3]);
        for c in 0..3 {
            // Gray is replicated to R, G and B.
            assert_eq!(
                &t.data()[c * 6..c * 6 + 6],
                &[0., 40., 80., 1., 41., 81.],
                "{name} channel {c}"
            );
        }
    }
}

#[test]
fn sixteen_bit_images_are_scaled_to_0_255() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rgb16.png");
    // 65535 → 255, 257 → 1, 0 → 0, 32768 → 32768·255/65535 = 127.50195…
    let img = image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::from_fn(2, 1, |x, _| {
        image::Rgb(if x == 0 {
            [65535, 257, 0]
        } else {
            [32768, 65535, 65535]
        })
    });
    img.save(&p).unwrap();
    let t = read_image(&p).unwrap();
    assert_eq!(t.shape(), &[1, 3, 1, 2]);
    let want = [255.0, 32768.0 * 255.0 / 65535.0, 1.0, 255.0, 0.0, 255.0];
    for (g, w) in t.data().iter().zip(want) {
        assert!((g - w).abs() < 1e-4, "{g} vs {w}");
    }
    let g16 = dir.path().join("gray16.png");
    write_gray16_png(&g16, 2, 1, &[514, 65535]).unwrap();
    let t = read_image(&g16).unwrap();
    assert_eq!(t.data(), &[2.0, 255.0, 2.0, 255.0, 2.0, 255.0]);
}

#[test]
fn jpeg_reads_the_aloe_photograph() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/aloe/aloeL.jpg");
    let t = read_image(&path).unwrap();
    assert_eq!(t.shape(), &[1, 3, 1110, 1282]);
    assert!(t
        .data()
        .iter()
        .all(|v| (0.0..=255.0).contains(v) && v.fract() == 0.0));
    let mean = t.data().iter().map(|&v| v as f64).sum::<f64>() / t.len() as f64;
    assert!(
        mean > 20.0 && mean < 235.0,
        "a photograph, not a flat image: mean {mean}"
    );
}

#[test]
fn unreadable_truncated_and_foreign_images_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let png = {
        let mut b = Vec::new();
        image::RgbImage::from_fn(40, 40, |x, y| {
            image::Rgb([((x * 7) ^ (y * 3)) as u8, x as u8, y as u8])
        })
        .write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png)
        .unwrap();
        b
    };
    std::fs::write(p("trunc.png"), &png[..png.len() / 2]).unwrap();
    let jpeg =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/aloe/aloeL.jpg")).unwrap();
    // Cut mid-scan: a decoder alone would pad the missing rows with grey.
    std::fs::write(p("trunc.jpg"), &jpeg[..jpeg.len() / 3]).unwrap();
    std::fs::write(p("garbage.png"), b"this is not an image at all").unwrap();
    std::fs::write(p("gif.png"), b"GIF89a\x01\x00\x01\x00\x00\x00\x00;").unwrap();
    let cases = [
        ("missing.png", "cannot read"),
        ("trunc.png", "cannot decode image"),
        ("trunc.jpg", "truncated JPEG"),
        ("garbage.png", "not a PNG or JPEG image"),
        ("gif.png", "not a PNG or JPEG image"),
    ];
    for (name, problem) in cases {
        let e = read_image(&p(name)).unwrap_err().to_string();
        assert!(e.contains(name) && e.contains(problem), "{name}: {e}");
        assert!(!e.contains('\n'), "one line: {e:?}");
    }
    // The whole JPEG is fine.
    std::fs::write(p("whole.jpg"), &jpeg).unwrap();
    read_image(&p("whole.jpg")).unwrap();
}

#[test]
fn masks_read_the_first_channel() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("mask0nocc.png");
    image::GrayImage::from_fn(3, 1, |x, _| image::Luma([[255, 128, 0][x as usize]]))
        .save(&p)
        .unwrap();
    let m = read_mask(&p).unwrap();
    assert_eq!(m.shape(), &[1, 1, 1, 3]);
    assert_eq!(m.data(), &[255.0, 128.0, 0.0]);
}

// ---- PFM ---------------------------------------------------------------------------------

#[test]
fn pfm_layout_is_middlebury_bottom_to_top_little_endian() {
    // 3 wide, 2 tall: top row 1 2 3, bottom row 4 5 6.
    let t = Tensor::new(&[1, 1, 2, 3], vec![1.0f32, 2., 3., 4., 5., 6.]);
    let bytes = encode_pfm(&t);
    let header = b"Pf\n3 2\n-1\n";
    assert_eq!(&bytes[..header.len()], header);
    let body: Vec<f32> = bytes[header.len()..]
        .chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(
        body,
        [4., 5., 6., 1., 2., 3.],
        "the bottom row is stored first"
    );
}

#[test]
fn pfm_round_trip_keeps_every_bit_including_nan_and_inf() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("d.pfm");
    let vals = vec![
        0.0f32,
        -0.0,
        1.5,
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        1e-40,
        123.456,
    ];
    let t = Tensor::new(&[1, 1, 2, 4], vals.clone());
    write_pfm(&path, &t).unwrap();
    let back = read_pfm(&path).unwrap();
    assert_eq!(back.shape(), &[1, 1, 2, 4]);
    assert_eq!(bits(back.data()), bits(&vals));
    // As ground truth, NaN and ±inf are invalid, the rest valid.
    let gt = read_disparity(&path, GtFormat::Pfm).unwrap();
    assert_eq!(gt.valid.data(), &[1., 1., 1., 0., 0., 0., 1., 1.]);
}

/// A PFM built by hand: `magic`, `w h`, `scale`, then `rows` (top to bottom) stored bottom to
/// top in the byte order the scale's sign says, with `channels` samples per pixel.
fn hand_pfm(
    magic: &str,
    w: usize,
    scale: &str,
    rows: &[Vec<[f32; 3]>],
    channels: usize,
) -> Vec<u8> {
    let mut b = format!("{magic}\n{w} {}\n{scale}\n", rows.len()).into_bytes();
    let little = scale.starts_with('-');
    for row in rows.iter().rev() {
        for px in row {
            for v in &px[..channels] {
                b.extend(if little {
                    v.to_le_bytes()
                } else {
                    v.to_be_bytes()
                });
            }
        }
    }
    b
}

#[test]
fn pfm_big_endian_and_three_channel_files() {
    let rows = vec![
        vec![[1.0, 9.0, 9.0], [2.0, 9.0, 9.0]],
        vec![[3.0, 8.0, 8.0], [4.0, 8.0, 8.0]],
    ];
    let p = Path::new("hand.pfm");
    let be = decode_pfm(&hand_pfm("Pf", 2, "1.0", &rows, 1), p).unwrap();
    assert_eq!(be.data(), &[1., 2., 3., 4.], "big-endian (positive scale)");
    let le = decode_pfm(&hand_pfm("Pf", 2, "-0.5", &rows, 1), p).unwrap();
    assert_eq!(le.data(), &[1., 2., 3., 4.]);
    let color = decode_pfm(&hand_pfm("PF", 2, "-1", &rows, 3), p).unwrap();
    assert_eq!(color.shape(), &[1, 1, 2, 2]);
    assert_eq!(color.data(), &[1., 2., 3., 4.], "PF: channel 0");
    // The header may end its lines with CR LF.
    let mut crlf = b"Pf\r\n2 1\r\n-1\r\n".to_vec();
    crlf.extend([5.0f32, 6.0].iter().flat_map(|v| v.to_le_bytes()));
    assert_eq!(decode_pfm(&crlf, p).unwrap().data(), &[5., 6.]);
}

#[test]
fn malformed_pfm_headers_and_byte_counts_are_errors() {
    let rows = vec![vec![[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]];
    let good = hand_pfm("Pf", 2, "-1", &rows, 1);
    let p = Path::new("bad.pfm");
    let mut long = good.clone();
    long.push(0);
    let cases: Vec<(Vec<u8>, &str)> = vec![
        (
            b"P6\n2 1\n255\n......".to_vec(),
            "does not start with \"Pf\" or \"PF\"",
        ),
        (b"".to_vec(), "does not start with"),
        (
            b"Pf\nx 1\n-1\n12345678".to_vec(),
            "width \"x\" is not a positive integer",
        ),
        (
            b"Pf\n2 0\n-1\n".to_vec(),
            "height \"0\" is not a positive integer",
        ),
        (b"Pf\n2 1\n".to_vec(), "no scale"),
        (
            b"Pf\n2 1\nabc\n12345678".to_vec(),
            "scale \"abc\" is not a number",
        ),
        (
            b"Pf\n2 1\n0\n12345678".to_vec(),
            "must be a non-zero number",
        ),
        (b"Pf\n2 1\n-1".to_vec(), "no line break after the scale"),
        (
            good[..good.len() - 1].to_vec(),
            "needs 8 data bytes, the file has 7",
        ),
        (long, "needs 8 data bytes, the file has 9"),
        (
            b"Pf\n99999999999 99999999999\n-1\n".to_vec(),
            "is too large",
        ),
        (
            b"Pf\n100000 100000\n-1\n".to_vec(),
            "needs 40000000000 data bytes, the file has 0",
        ),
    ];
    for (bytes, want) in cases {
        let e = decode_pfm(&bytes, p).unwrap_err().to_string();
        assert!(
            e.starts_with("bad.pfm: ") && e.contains(want),
            "{want:?} not in {e:?}"
        );
    }
    assert!(decode_pfm(&good, p).is_ok());
}

// ---- PNG ground truth --------------------------------------------------------------------

#[test]
fn kitti_png_round_trip_and_validity() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("disp.png");
    // round(256·d): 1.5 → 384; 0.001 → 1 (clamped up: still valid); 300 → 76800 → 65535;
    // 0, −2, NaN → 0 (invalid).
    let d = Tensor::new(
        &[1, 1, 1, 7],
        vec![1.5f32, 0.001, 300.0, 0.0, -2.0, f32::NAN, 10.2],
    );
    write_kitti_png(&path, &d).unwrap();
    let raw = image::open(&path).unwrap();
    let raw = raw.as_luma16().expect("16-bit gray").as_raw().clone();
    assert_eq!(raw, [384, 1, 65535, 0, 0, 0, 2611]);
    let gt = read_disparity(&path, GtFormat::Kitti16).unwrap();
    assert_eq!(
        gt.disp.data(),
        &[
            1.5,
            1.0 / 256.0,
            65535.0 / 256.0,
            0.,
            0.,
            0.,
            2611.0 / 256.0
        ]
    );
    assert_eq!(gt.valid.data(), &[1., 1., 1., 0., 0., 0., 1.]);
    assert_eq!(GtFormat::detect(&path).unwrap(), GtFormat::Kitti16);
    // A 16-bit file is not 8-bit ground truth.
    let e = read_disparity(&path, GtFormat::Png8)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("expected a 8-bit gray PNG for png8 ground truth, found 16-bit gray"),
        "{e}"
    );
}

#[test]
fn eight_bit_png_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("aloeGT.png");
    image::GrayImage::from_fn(3, 1, |x, _| image::Luma([[0, 43, 211][x as usize]]))
        .save(&path)
        .unwrap();
    let gt = read_disparity(&path, GtFormat::Png8).unwrap();
    assert_eq!(gt.disp.data(), &[0., 43., 211.]);
    assert_eq!(gt.valid.data(), &[0., 1., 1.]);
    assert_eq!(GtFormat::detect(&path).unwrap(), GtFormat::Png8);
    let e = read_disparity(&path, GtFormat::Kitti16)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("aloeGT.png") && e.contains("found 8-bit gray"),
        "{e}"
    );
    let rgb = dir.path().join("rgb.png");
    write_rgb_png(&rgb, 1, 1, &[1, 2, 3]).unwrap();
    let e = GtFormat::detect(&rgb).unwrap_err().to_string();
    assert!(
        e.contains("cannot tell the ground-truth format of a 8-bit RGB image"),
        "{e}"
    );
    assert_eq!("pfm".parse::<GtFormat>().unwrap(), GtFormat::Pfm);
    assert!("png"
        .parse::<GtFormat>()
        .unwrap_err()
        .contains("pfm, png8, kitti16"));
}

// ---- colour map --------------------------------------------------------------------------

#[test]
fn turbo_polynomial_ends_and_colorized_maps() {
    // The fit's constant terms at 0 and its coefficient sums at 1, ×255, rounded:
    // r(0) = 0.13572138 → 35, g(0) = 0.09140261 → 23, b(0) = 0.10667330 → 27;
    // r(1) = 0.56586 → 144, g(1) = 0.05039 → 13, b(1) = −0.02552 → 0 (clamped).
    assert_eq!(turbo(0.0), [35, 23, 27]);
    assert_eq!(turbo(1.0), [144, 13, 0]);
    assert_eq!(turbo(-3.0), turbo(0.0), "clamped");
    // The middle of Turbo is a bright green-yellow: green high, blue low.
    let mid = turbo(0.5);
    assert!(mid[1] > 200 && mid[2] < 120 && mid[0] > 100, "{mid:?}");
    let d = Tensor::new(&[1, 1, 1, 4], vec![10.0f32, f32::NAN, 20.0, 15.0]);
    assert_eq!(value_range(&d), (10.0, 20.0));
    let rgb = colorize(&d, (10.0, 20.0));
    assert_eq!(&rgb[0..3], &turbo(0.0));
    assert_eq!(&rgb[3..6], &[0, 0, 0], "NaN is black");
    assert_eq!(&rgb[6..9], &turbo(1.0));
    assert_eq!(&rgb[9..12], &turbo(0.5));
    assert_eq!(
        value_range(&Tensor::new(&[1, 1, 1, 2], vec![3.0f32, 3.0])),
        (3.0, 4.0)
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.png");
    assert_eq!(write_color_png(&path, &d).unwrap(), (10.0, 20.0));
    let img = image::open(&path).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (4, 1));
    assert_eq!(img.into_raw(), rgb);
}

// ---- atomic writes -----------------------------------------------------------------------

#[test]
fn writes_are_atomic_and_check_their_folder_first() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("no/such/folder/d.pfm");
    let e = check_output_path(&missing).unwrap_err().to_string();
    assert!(e.contains("d.pfm") && e.contains("does not exist"), "{e}");
    let t = Tensor::new(&[1, 1, 1, 1], vec![1.0f32]);
    assert!(write_pfm(&missing, &t).is_err());
    assert!(!dir.path().join("no").exists());
    let e = check_output_path(dir.path()).unwrap_err().to_string();
    assert!(e.contains("is a folder"), "{e}");
    // Overwriting replaces the file whole; no temporary file stays behind.
    let path = dir.path().join("f.bin");
    write_atomic(&path, b"first").unwrap();
    write_atomic(&path, b"second").unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"second");
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, ["f.bin"]);
}

//! `vision match` through files: what the lead's `chameleon vision match`
//! calls, on a picture written to disk as PNG and PGM.

use chameleon::vision::cli::{VisionCommand, match_files, run};
use chameleon::vision::image_file::encode_pgm;

/// A smooth dark blob on a gradient, `w` x `h`, centred at (cx, cy).
fn blob(w: usize, h: usize, cx: f64, cy: f64) -> Vec<u8> {
    (0..w * h)
        .map(|k| {
            let (u, v) = ((k % w) as f64, (k / w) as f64);
            let r2 = (u - cx).powi(2) + (v - cy).powi(2);
            (210.0 - 160.0 * (-r2 / 40.0).exp() - 0.05 * u).round() as u8
        })
        .collect()
}

#[test]
fn match_finds_the_template_to_a_tenth_of_a_pixel_in_png_and_pgm() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (200, 150);
    let image = blob(w, h, 120.4, 61.7);
    // The template: the same blob centred in a 21x21 picture.
    let template = blob(21, 21, 10.0, 10.0);
    let image_png = dir.path().join("frame.png");
    image::GrayImage::from_raw(w as u32, h as u32, image.clone())
        .unwrap()
        .save(&image_png)
        .unwrap();
    let template_pgm = dir.path().join("template.pgm");
    std::fs::write(&template_pgm, encode_pgm(21, 21, &template)).unwrap();

    let whole = match_files(&template_pgm, &image_png, None).unwrap();
    assert!(
        (whole.x - 120.4).abs() < 0.1 && (whole.y - 61.7).abs() < 0.1,
        "{whole:?}"
    );
    assert!(whole.score > 0.99);
    let windowed = match_files(&template_pgm, &image_png, Some("90,30,60,60")).unwrap();
    assert_eq!((windowed.x, windowed.y), (whole.x, whole.y));

    // A window the template cannot lie in, and a file that is not an image.
    let e = match_files(&template_pgm, &image_png, Some("0,0,10,10")).unwrap_err();
    assert!(e.to_string().contains("does not fit"), "{e}");
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"no").unwrap();
    let e = match_files(&junk, &image_png, None).unwrap_err();
    assert!(e.to_string().contains("junk.png"), "{e}");

    let cmd = VisionCommand::Match {
        template: template_pgm,
        image: image_png,
        window: None,
        json: true,
    };
    assert_eq!(run(&cmd).unwrap(), std::process::ExitCode::SUCCESS);
}

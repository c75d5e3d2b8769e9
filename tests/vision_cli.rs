//! `vision match` through files: what the lead's `chameleon vision match`
//! calls, on a picture written to disk as PNG and PGM.

use chameleon::vision::cli::{MatchBounds, VisionCommand, match_files, run};
use chameleon::vision::image_file::encode_pgm;
use chameleon::vision::ncc::{CrossTerm, NccScratch};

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

    let whole = match_files(&template_pgm, &image_png, None, 0, &MatchBounds::default()).unwrap();
    let (x, y) = (whole.x.unwrap(), whole.y.unwrap());
    assert!(
        (x - 120.4).abs() < 0.1 && (y - 61.7).abs() < 0.1,
        "{whole:?}"
    );
    assert!(whole.score.unwrap() > 0.99);
    let windowed = match_files(
        &template_pgm,
        &image_png,
        Some("90,30,60,60"),
        0,
        &MatchBounds::default(),
    )
    .unwrap();
    assert_eq!((windowed.x, windowed.y), (whole.x, whole.y));

    // A window the template cannot lie in, and a file that is not an image.
    let e = match_files(
        &template_pgm,
        &image_png,
        Some("0,0,10,10"),
        0,
        &MatchBounds::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("does not fit"), "{e}");
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"no").unwrap();
    let e = match_files(&junk, &image_png, None, 0, &MatchBounds::default()).unwrap_err();
    assert!(e.to_string().contains("junk.png"), "{e}");

    let cmd = VisionCommand::Match {
        template: template_pgm,
        image: image_png,
        window: None,
        json: true,
        repeat: 3,
        max_image_px: MatchBounds::default().max_image_px,
        max_work: MatchBounds::default().max_work,
    };
    assert_eq!(run(&cmd).unwrap(), std::process::ExitCode::SUCCESS);
}

/// What the user gets on bad input: the exit code and the message of the
/// binary itself (2 for bad input, 1 for no match).
#[test]
fn bad_input_exits_2_and_a_flat_image_matches_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, w: usize, h: usize, pixels: &[u8]| {
        let path = dir.path().join(name);
        std::fs::write(&path, encode_pgm(w, h, pixels)).unwrap();
        path
    };
    let image = write("frame.pgm", 80, 60, &blob(80, 60, 40.3, 30.6));
    let template = write("t.pgm", 21, 21, &blob(21, 21, 10.0, 10.0));
    let flat_template = write("flat.pgm", 8, 8, &[120; 64]);
    let tiny = write("tiny.pgm", 1, 1, &[9]);
    let big = write("big.pgm", 200, 200, &blob(200, 200, 100.0, 100.0));
    let wider = write("wider.pgm", 100, 20, &blob(100, 20, 50.0, 10.0));
    let flat_image = write("flat_frame.pgm", 80, 60, &[77; 80 * 60]);
    let run_cli = |args: &[&std::ffi::OsStr]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_chameleon"))
            .arg("vision")
            .arg("match")
            .args(args)
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stdout).to_string(),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };
    let os = |p: &std::path::Path| p.as_os_str().to_owned();
    let t = std::ffi::OsString::from("--template");
    let i = std::ffi::OsString::from("--image");
    for (bad, says) in [
        (&flat_template, "flat"),
        (&tiny, "at least 3x3"),
        (&big, "more than 33025 pixels"),
        (&wider, "does not fit"),
    ] {
        let (code, _, err) = run_cli(&[&t, &os(bad), &i, &os(&image)]);
        assert_eq!(code, Some(2), "{bad:?}: {err}");
        assert!(err.contains(says), "{err}");
    }
    let (code, out, err) = run_cli(&[&t, &os(&template), &i, &os(&flat_image), "--json".as_ref()]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        out.contains(r#""matched":false"#) && out.contains(r#""x":null"#),
        "{out}"
    );
    // The bounds: the image's pixels, checked before decoding, and the work.
    let (code, _, err) = run_cli(&[
        &t,
        &os(&template),
        &i,
        &os(&image),
        "--max-image-px".as_ref(),
        "4000".as_ref(),
    ]);
    assert_eq!(code, Some(2));
    assert!(err.contains("over the bound of 4000 pixels"), "{err}");
    let (code, _, err) = run_cli(&[
        &t,
        &os(&template),
        &i,
        &os(&image),
        "--max-work".as_ref(),
        "100000".as_ref(),
    ]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--max-work 100000"), "{err}");
    // And a good one, timed warm.
    let (code, out, err) = run_cli(&[
        &t,
        &os(&template),
        &i,
        &os(&image),
        "--json".as_ref(),
        "--repeat".as_ref(),
        "5".as_ref(),
    ]);
    assert_eq!(code, Some(0), "{err}");
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(report["repeat"], 5);
    assert!((report["x"].as_f64().unwrap() - 40.3).abs() < 0.1, "{out}");
    assert!(report["cold_micros"].as_u64().is_some() && report["micros"].as_u64().is_some());
    // The score map alone is part of the whole search.
    let search = report["search_micros"].as_u64().unwrap();
    assert!(search <= report["micros"].as_u64().unwrap() + 1, "{out}");
    // The cross term as the library chooses it for these sizes (21x21 over
    // 60x40 positions).
    let expected = match NccScratch::default().cross_term_for(21, 21, 60, 40) {
        CrossTerm::Kernel => "kernel",
        CrossTerm::Fft => "fft",
    };
    assert_eq!(report["cross_term"], expected, "{out}");
}

//! The experiment end to end at a tiny size: every output is written, the
//! CSV is complete and finite, and the report's verdicts follow from it.

use vkem::experiments::paper::{run, ExperimentConfig};

#[test]
fn tiny_experiment_writes_a_consistent_report() {
    let device = crate::common::device();
    let out = crate::common::scratch("experiment");
    let config = ExperimentConfig {
        size: 16,
        angles: 10,
        detector_rows: None,
        // Pixels that integrate over their area, modelled by 2 x 2 rays.
        data_rays: 3,
        model_rays: 2,
        model: vkem::model::chord::Model::Sampled,
        function_grid_cubes: 1 << 18,
        iterations: 3,
        noise_psnr: vec![30.0],
        noiseless: true,
        seed: 4,
        small_spheres: true,
        object: "shepp-logan".into(),
        map: None,
        mlem: true,
        out: out.to_path_buf(),
    };
    let report = run(&device, &config, |_, _, _| {}).unwrap();
    crate::common::assert_clean(&device);
    let text = std::fs::read_to_string(&report).unwrap();
    let csv = std::fs::read_to_string(out.join("rmse.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    // 2 noise levels x 3 lattices x iterates 0..=3.
    assert_eq!(rows.len(), 2 * 3 * 4);
    for r in &rows {
        let rmse: f64 = r[4].parse().unwrap();
        assert!(rmse.is_finite() && rmse > 0.0, "{r:?}");
    }
    let final_rmse = |noise: &str, lattice: &str| -> f64 {
        rows.iter()
            .find(|r| r[0] == noise && r[1] == lattice && r[3] == "3")
            .unwrap()[4]
            .parse()
            .unwrap()
    };
    let better = ["noiseless", "PSNR 30"]
        .iter()
        .all(|n| final_rmse(n, "bcc-equal") < final_rmse(n, "cc"));
    let claim = text
        .lines()
        .find(|l| l.starts_with("1. *BCC is more accurate"))
        .expect("claim 1 in the report");
    assert_eq!(claim.contains("**not supported**"), !better, "{claim}");
    for name in [
        "rmse-noiseless.png",
        "profile-psnr-30.png",
        "slice-bcc-equal-psnr-30-native.png",
        "spheres-cc-mip.png",
    ] {
        let img = image::open(out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(img.width() > 0);
    }
    assert!(text.contains("## Small spheres"));
    assert!(text.contains("mean of 3 x 3 exact line integrals"));
    // The function-space errors: finite, and the verdict table follows them.
    let fs = std::fs::read_to_string(out.join("function_space.csv")).unwrap();
    let fs: Vec<Vec<&str>> = fs.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(fs.len(), 2 * 3);
    let function = |noise: &str, lattice: &str| -> f64 {
        let row = fs
            .iter()
            .find(|r| r[0] == noise && r[1] == lattice)
            .unwrap();
        let (plain, smoothed): (f64, f64) = (row[3].parse().unwrap(), row[6].parse().unwrap());
        assert!(plain.is_finite() && plain > 0.0 && smoothed.is_finite() && smoothed > 0.0);
        plain
    };
    for noise in ["noiseless", "PSNR 30"] {
        let better = function(noise, "bcc-equal") < function(noise, "cc");
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("| {noise} | function RMSE |")))
            .expect("the function RMSE's verdict");
        let says = line.split('|').nth(3).unwrap().trim();
        assert_eq!(says, if better { "yes" } else { "no" }, "{line}");
    }
    let crc = std::fs::read_to_string(out.join("contrast_noise.csv")).unwrap();
    assert!(crc.lines().count() > 1, "{crc}");
    assert!(image::open(out.join("contrast-noise-psnr-30.png")).is_ok());

    // One noise level per call: the same figures as in the call of all
    // (but the seconds each iteration took).
    let alone = crate::common::scratch("experiment-alone");
    let level_only = ExperimentConfig {
        noiseless: false,
        small_spheres: false,
        out: alone.to_path_buf(),
        ..config
    };
    run(&device, &level_only, |_, _, _| {}).unwrap();
    crate::common::assert_clean(&device);
    for table in ["rmse.csv", "function_space.csv", "contrast_noise.csv"] {
        let level_rows = |dir: &std::path::Path| -> Vec<String> {
            let text = std::fs::read_to_string(dir.join(table)).unwrap();
            let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
            text.lines()
                .filter(|l| l.starts_with("PSNR 30,"))
                .map(|l| {
                    let fields = l.split(',').zip(&header);
                    let kept = fields.filter(|(_, h)| **h != "seconds").map(|(f, _)| f);
                    kept.collect::<Vec<_>>().join(",")
                })
                .collect()
        };
        let (all, one) = (level_rows(&out), level_rows(&alone));
        assert!(!all.is_empty(), "{table}");
        assert_eq!(
            all, one,
            "{table}: PSNR 30 alone differs from PSNR 30 with noiseless"
        );
        let text = std::fs::read_to_string(alone.join(table)).unwrap();
        assert!(
            !text.contains("noiseless"),
            "{table} of the level alone: {text}"
        );
    }
}

/// The experiment on Gaussian blobs with MAP at two betas: every setting's
/// rows are written, MLEM's and each beta's; the noisy runs' noise is
/// measured against the noiseless ones (finite, and lower at the larger
/// beta on every lattice: more smoothing, less noise), and the report
/// judges MAP along the sweep.
#[test]
fn a_map_sweep_on_blobs_is_judged_at_matched_contrast() {
    let device = crate::common::device();
    let out = crate::common::scratch("experiment-blobs");
    let config = ExperimentConfig {
        size: 16,
        angles: 12,
        detector_rows: None,
        data_rays: 1,
        model_rays: 1,
        model: vkem::model::chord::Model::Sampled,
        function_grid_cubes: 1 << 18,
        iterations: 3,
        noise_psnr: vec![25.0],
        noiseless: true,
        seed: 2,
        small_spheres: true,
        object: "blobs".into(),
        map: Some(vkem::experiments::paper::MapSweep {
            kind: vkem::model::prior::PriorKind::RelativeDifference {
                gamma: 2.0,
                epsilon: 0.0,
            },
            betas: vec![0.003, 0.05],
        }),
        mlem: true,
        out: out.to_path_buf(),
    };
    let report = run(&device, &config, |_, _, _| {}).unwrap();
    crate::common::assert_clean(&device);
    let text = std::fs::read_to_string(&report).unwrap();
    assert!(text.contains("Gaussian blobs") && text.contains("### MAP along the beta sweep"));
    // Small spheres belong to Shepp-Logan's experiment.
    assert!(!text.contains("## Small spheres"));
    let csv = std::fs::read_to_string(out.join("rmse.csv")).unwrap();
    // 2 noise levels x 3 regularisers x 3 lattices x iterates 0..=3.
    assert_eq!(csv.lines().skip(1).count(), 2 * 3 * 3 * 4);
    let crc = std::fs::read_to_string(out.join("contrast_noise.csv")).unwrap();
    let noise = |setting: &str, lattice: &str| -> f64 {
        crc.lines()
            .find(|l| l.starts_with(&format!("{setting},{lattice},3,")))
            .unwrap_or_else(|| panic!("{setting} {lattice} in {crc}"))
            .rsplit(',')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    for lattice in ["cc", "bcc-equal", "bcc-fewer"] {
        // Noiseless data: no noise to measure.
        assert!(noise("noiseless", lattice).is_nan(), "{lattice}");
        let weak = noise("PSNR 25, RDP beta 0.003", lattice);
        let strong = noise("PSNR 25, RDP beta 0.05", lattice);
        assert!(
            weak.is_finite() && strong.is_finite() && strong < weak,
            "{lattice}: noise {strong} at beta 0.05 against {weak} at 0.003"
        );
    }
    // Noise at matched contrast for the noisy level (at this size the
    // sweeps' CRC ranges may not meet: then the row says so), none for the
    // noiseless one; a noisy run's CRC is its noiseless twin's.
    assert!(text.contains("| PSNR 25 | noise at"), "{text}");
    assert!(
        !text.contains("| noiseless | noise at CRC")
            && !text.contains("| noiseless | noise at matched"),
        "{text}"
    );
    let crc_of = |noise: &str, lattice: &str| -> String {
        let row = text
            .lines()
            .find(|l| l.starts_with(&format!("| {noise} | {lattice} | 0.05 |")))
            .unwrap_or_else(|| panic!("{noise} {lattice} in {text}"));
        row.split('|').nth(4).unwrap().trim().to_string()
    };
    for lattice in ["CC", "BCC equal", "BCC -29%"] {
        assert_eq!(crc_of("PSNR 25", lattice), crc_of("noiseless", lattice));
    }
    assert!(image::open(out.join("slice-cc-psnr-25-rdp-beta-0.05.png")).is_ok());
}

/// The SPECT scene at a small size: the uncorrected image cups, the
/// attenuation inside the pair flattens the water and raises the hot
/// sphere, the background's model lowers the error further, the
/// collimator's response raises the hot sphere's recovery again; every
/// picture and the report are written.
#[test]
fn spect_scene_shows_cupping_and_its_correction() {
    use vkem::experiments::spect::{run, SpectConfig};
    let device = crate::common::device();
    let out = crate::common::scratch("spect");
    let config = SpectConfig {
        size: 24,
        angles: 24,
        iterations: 15,
        ..SpectConfig::demo(out.to_path_buf())
    };
    let f = run(&device, &config).unwrap();
    crate::common::assert_clean(&device);
    let (none, mu, all, sharp) = (&f[0], &f[1], &f[2], &f[3]);
    assert!(
        none.centre_to_rim < 0.85,
        "no correction: centre/rim {}",
        none.centre_to_rim
    );
    for corrected in [mu, all] {
        assert!(
            (corrected.centre_to_rim - 1.0).abs() <= 0.1,
            "{}: centre/rim {}",
            corrected.name,
            corrected.centre_to_rim
        );
        assert!(
            corrected.hot_recovery > none.hot_recovery + 0.2,
            "{}: {corrected:?} vs {none:?}",
            corrected.name
        );
    }
    assert!(
        all.relative_rmse < mu.relative_rmse && mu.relative_rmse < none.relative_rmse,
        "RMSE: {f:?}"
    );
    assert!(
        sharp.hot_recovery > all.hot_recovery + 0.02,
        "the collimator's response: {sharp:?} vs {all:?}"
    );
    assert!((sharp.centre_to_rim - 1.0).abs() <= 0.1, "{sharp:?}");
    for name in [
        "report.md",
        "truth.png",
        "mu.png",
        "no-correction.png",
        "attenuation.png",
        "attenuation-background.png",
        "attenuation-background-collimator.png",
        "profile.png",
    ] {
        assert!(out.join(name).is_file(), "{name} not written");
    }
}

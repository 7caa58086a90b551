//! The command line as a user runs it, in child processes: determinism with
//! any number of lavapipe threads, and Ctrl-C.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{
    check_run as check, mean_relative_error_where_bright, project_like, projection_values, scratch,
    simulated_scan, write_text,
};

fn vkem() -> Command {
    crate::common::vkem_command()
}

fn simulate(dir: &Path, detector: &str, angles: &str) -> PathBuf {
    let p = dir.join("proj");
    let out = vkem()
        .args(["simulate", "-o"])
        .arg(&p)
        .args(["--detector", detector, "--angles", angles, "--psnr", "30"])
        .output()
        .unwrap();
    check("simulate", &out);
    p
}

/// The gather writes each lattice point from one invocation and sums in a
/// fixed order, with no atomics on data: the volume is bit-identical
/// however many threads lavapipe runs.
#[test]
fn reconstructions_are_bit_identical_with_any_number_of_lavapipe_threads() {
    let dir = scratch("threads");
    let proj = simulate(&dir, "20,20", "16");
    let mut volumes = Vec::new();
    for threads in ["1", "2", "5"] {
        for lattice in ["cc", "bcc"] {
            let out_path = dir.join(format!("rec-{lattice}-{threads}"));
            let out = vkem()
                .env("LP_NUM_THREADS", threads)
                .arg("reconstruct")
                .arg(&proj)
                .arg("-o")
                .arg(&out_path)
                .args(["--lattice", lattice, "--iterations", "6", "--validate"])
                .args(["--device", "llvmpipe"])
                .output()
                .unwrap();
            check("reconstruct", &out);
            let bytes = std::fs::read(out_path.with_extension("raw")).unwrap();
            volumes.push((lattice, threads, bytes));
        }
    }
    for (lattice, threads, bytes) in &volumes {
        let (_, _, first) = volumes.iter().find(|(l, _, _)| l == lattice).unwrap();
        assert!(
            bytes == first,
            "{lattice} with LP_NUM_THREADS={threads} differs from the first run"
        );
    }
}

/// Ctrl-C during a long reconstruction: the process stops between
/// submits, says so, exits with 130 and writes nothing (no output under its
/// final name, no temporary file left).
#[test]
fn ctrl_c_leaves_no_output() {
    let dir = scratch("interrupt");
    let proj = simulate(&dir, "24,24", "24");
    let out_path = dir.join("rec");
    let child = vkem()
        .arg("reconstruct")
        .arg(&proj)
        .arg("-o")
        .arg(&out_path)
        .args(["--iterations", "100000", "--iterations-per-submit", "4"])
        .args(["--device", "llvmpipe"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(3));
    // The shell's built-in kill: no procps needed on a minimal machine.
    let kill = Command::new("sh")
        .args(["-c", &format!("kill -INT {}", child.id())])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(
        stderr.contains("interrupted (Ctrl-C) after iteration"),
        "{stderr}"
    );
    let mut left: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with("proj"))
        .collect();
    left.sort();
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// `--export` writes the volume for viewers beside the native one: a CC
/// volume's NIfTI and MetaImage files read back to the same lattice and
/// values, and a NIfTI file serves as a start (`--initial`).
#[test]
fn reconstruct_exports_nifti_and_metaimage_that_read_back_and_start_again() {
    let dir = scratch("export");
    let proj = simulate(&dir, "12,12", "8");
    let out_path = dir.join("rec");
    let out = vkem()
        .arg("reconstruct")
        .arg(&proj)
        .arg("-o")
        .arg(&out_path)
        .args([
            "--iterations",
            "2",
            "--export",
            "nii.gz,mha,mhd",
            "--validate",
        ])
        .output()
        .unwrap();
    check("reconstruct --export", &out);
    let (lattice, native) = vkem::io::read_volume(&out_path).unwrap();
    for ext in ["nii.gz", "mha", "mhd"] {
        let (l, values) = vkem::io::read_volume(&dir.join(format!("rec.{ext}"))).unwrap();
        assert_eq!(values, native, "{ext}");
        assert_eq!(l.dims, lattice.dims, "{ext}");
        assert!((l.spacing - lattice.spacing).abs() < 1e-6 * lattice.spacing);
        for k in 0..3 {
            assert!((l.origin[k] - lattice.origin[k]).abs() < 1e-6, "{ext}");
        }
    }
    let again = dir.join("again");
    let out = vkem()
        .arg("reconstruct")
        .arg(&proj)
        .arg("-o")
        .arg(&again)
        .arg("--initial")
        .arg(dir.join("rec.nii.gz"))
        .args(["--iterations", "1", "--validate"])
        .output()
        .unwrap();
    check("reconstruct --initial rec.nii.gz", &out);
}

/// `-o NAME.nii` (any viewer's name) writes that file, with vkem's pair
/// NAME.raw + NAME.json beside it holding the same values; an OSEM run's
/// summary gives its final log-likelihood, never NaN.
#[test]
fn an_output_named_for_a_viewer_is_written_in_that_format() {
    let dir = scratch("output-format");
    let proj = simulate(&dir, "12,12", "8");
    for name in ["rec.nii", "rec2.nii.gz", "rec3.mha"] {
        let out = vkem()
            .arg("reconstruct")
            .arg(&proj)
            .arg("-o")
            .arg(dir.join(name))
            .args(["--iterations", "2", "--subsets", "2", "--validate"])
            .output()
            .unwrap();
        check(name, &out);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(!stdout.to_lowercase().contains("nan"), "{stdout}");
        assert!(stdout.contains("final log-likelihood"), "{stdout}");
        let (l, viewer) = vkem::io::read_volume(&dir.join(name)).unwrap();
        let stem = name.split('.').next().unwrap();
        let (lattice, native) = vkem::io::read_volume(&dir.join(format!("{stem}.json"))).unwrap();
        assert_eq!(viewer, native, "{name}");
        assert_eq!(l.dims, lattice.dims, "{name}");
        assert!(dir.join(format!("{stem}.raw")).exists(), "{name}");
        assert!(!dir.join(format!("{name}.raw")).exists(), "{name}");
    }
}

/// A scanner's folder of one TIFF per angle, without a sidecar, with the
/// geometry on the command line: the same volume, byte for byte, as the
/// vkem file with that geometry in its sidecar; and `--center-offset auto`
/// finds the simulated axis offset to a twentieth of a pixel.
#[test]
fn a_folder_of_per_angle_tiffs_reconstructs_with_the_geometry_on_the_command_line() {
    let dir = scratch("scan-folder");
    let proj = dir.join("scan.slices");
    let offset = 0.1;
    let out = vkem()
        .args(["simulate", "-o"])
        .arg(&proj)
        .args(["--detector", "16,16", "--angles", "12", "--psnr", "30"])
        .args(["--center-offset", &format!("{offset},0")])
        .output()
        .unwrap();
    check("simulate", &out);
    let folder = dir.join("scanner");
    std::fs::rename(&proj, &folder).unwrap();
    std::fs::rename(dir.join("scan.json"), dir.join("elsewhere.json")).unwrap();
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("elsewhere.json")).unwrap())
            .unwrap();
    let pitch = sidecar["pixel_size"][0].as_f64().unwrap();
    let run = |input: &Path, output: &str, extra: &[String]| {
        let out = vkem()
            .arg("reconstruct")
            .arg(input)
            .arg("-o")
            .arg(dir.join(output))
            .args(["--iterations", "2", "--validate"])
            .args(extra)
            .output()
            .unwrap();
        check(output, &out);
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    // The original, from its sidecar (its data moved with the folder).
    std::fs::write(dir.join("orig.json"), {
        let mut s = sidecar.clone();
        s["data"] = serde_json::json!({"format": "tiff-slices", "file": "scanner"});
        s.to_string()
    })
    .unwrap();
    run(&dir.join("orig"), "from-sidecar", &[]);
    let geometry = [
        "--angles".to_string(),
        "12".into(),
        "--pixel-size".into(),
        pitch.to_string(),
    ];
    let mut given = geometry.to_vec();
    given.extend(["--center-offset".into(), format!("{offset},0")]);
    run(&folder, "from-folder", &given);
    assert_eq!(
        std::fs::read(dir.join("from-sidecar.raw")).unwrap(),
        std::fs::read(dir.join("from-folder.raw")).unwrap()
    );
    let mut auto = geometry.to_vec();
    auto.extend(["--center-offset".into(), "auto".into()]);
    let said = run(&folder, "auto", &auto);
    assert!(said.contains("--center-offset auto"), "{said}");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("auto.json")).unwrap()).unwrap();
    let found = record["vkem"]["geometry"]["center_offset"][0]
        .as_f64()
        .unwrap();
    assert!(
        ((found - offset) / pitch).abs() < 0.05,
        "estimated {found}, simulated {offset} (pitch {pitch})"
    );
    assert_eq!(record["vkem"]["geometry"]["center_offset_estimated"], true);
    // A positive u_off puts the detector's centre on the axis's +u side:
    // the axis sits towards lower columns, at (Nu-1)/2 - u_off/du.
    let column = record["vkem"]["geometry"]["rotation_axis_column"]
        .as_f64()
        .unwrap();
    assert!(
        (column - (7.5 - offset / pitch)).abs() < 0.05,
        "axis column {column}"
    );
    assert!(
        said.contains(&format!(
            "the rotation axis is at column {column:.3} of 0..15"
        )) && said.contains("towards lower columns"),
        "{said}"
    );
    // Without --angles a folder is refused, saying what is missing.
    let out = vkem()
        .arg("reconstruct")
        .arg(&folder)
        .arg("-o")
        .arg(dir.join("none"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--angles"));
}

/// The exit status follows the failure's kind, not its words: a bad value
/// is the input's (2), a missing file the file system's (74), and either
/// message names what was wrong.
#[test]
fn the_exit_status_says_whose_the_failure_is() {
    let dir = scratch("exit-status");
    let proj = simulate(&dir, "8,8", "4");
    let run = |args: &[&std::ffi::OsStr]| {
        let out = vkem().arg("reconstruct").args(args).output().unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let output = dir.join("rec");
    let (code, stderr) = run(&[
        proj.as_os_str(),
        "-o".as_ref(),
        output.as_os_str(),
        "--iterations".as_ref(),
        "0".as_ref(),
    ]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("--iterations"), "{stderr}");
    let missing = dir.join("missing");
    let (code, stderr) = run(&[missing.as_os_str(), "-o".as_ref(), output.as_os_str()]);
    assert_eq!(code, Some(74), "{stderr}");
    assert!(stderr.contains("missing"), "{stderr}");
    assert!(!output.with_extension("raw").exists());
    // An existing output is kept unless --overwrite: refused before any
    // work (the file system's failure, 74), replaced when asked.
    let args = [proj.as_os_str(), "-o".as_ref(), output.as_os_str()];
    let (code, stderr) = run(&args);
    assert_eq!(code, Some(0), "{stderr}");
    let first = std::fs::read(output.with_extension("raw")).unwrap();
    let (code, stderr) = run(&[&args[..], &["--iterations".as_ref(), "3".as_ref()]].concat());
    assert_eq!(code, Some(74), "{stderr}");
    assert!(
        stderr.contains("rec.raw exists; pass --overwrite"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(output.with_extension("raw")).unwrap(), first);
    let again = [
        &args[..],
        &[
            "--iterations".as_ref(),
            "3".as_ref(),
            "--overwrite".as_ref(),
        ],
    ]
    .concat();
    let (code, stderr) = run(&again);
    assert_eq!(code, Some(0), "{stderr}");
    assert_ne!(std::fs::read(output.with_extension("raw")).unwrap(), first);
}

/// `vkem reconstruct` splits its wall time by stage: the sidecar records
/// every stage up to the read-back (each finite and non-negative, the
/// iterations' more than 0), and the printed line adds the writing and the
/// total, which is the stages' sum.
#[test]
fn reconstruct_reports_where_its_wall_time_went() {
    let dir = scratch("wall-split");
    let scan = crate::common::simulated_scan(&dir, &["--detector", "12,8", "--angles", "5"]);
    let (out_path, out) = crate::common::reconstruct_three(&scan, &dir, "rec", &[]);
    check("reconstruct", &out);
    let (_, sidecar) = vkem::io::output_paths(&out_path);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sidecar).unwrap()).unwrap();
    let wall = &json["vkem"]["wall_seconds"];
    let mut sum = 0.0;
    for stage in [
        "process_start",
        "reading",
        "engine",
        "sensitivities",
        "upload",
        "iterations",
        "read_back",
    ] {
        let s = wall[stage]
            .as_f64()
            .unwrap_or_else(|| panic!("{stage}: {wall}"));
        assert!(s.is_finite() && s >= 0.0, "{stage}: {s}");
        sum += s;
    }
    assert!(wall["iterations"].as_f64().unwrap() > 0.0, "{wall}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .find(|l| l.starts_with("wall time "))
        .unwrap_or_else(|| panic!("no wall-time line in {stdout}"));
    let total: f64 = line["wall time ".len()..]
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        total >= sum - 1e-3,
        "{line}: total below the recorded stages' {sum}"
    );
}

/// With subsets the log has the log-likelihood of the final estimate only,
/// or with `--log-likelihood each` of every full iteration's; another value
/// is refused by name before anything is written.
#[test]
fn reconstruct_logs_the_log_likelihood_it_is_asked_for() {
    let dir = scratch("log-likelihood");
    let proj = simulate(&dir, "12,12", "8");
    let logged = |name: &str, schedule: &str| -> Vec<bool> {
        let o = dir.join(name);
        let out = vkem()
            .arg("reconstruct")
            .arg(&proj)
            .arg("-o")
            .arg(&o)
            .args([
                "--iterations",
                "3",
                "--subsets",
                "4",
                "--log-likelihood",
                schedule,
            ])
            .output()
            .unwrap();
        check("reconstruct", &out);
        let log = std::fs::read_to_string(dir.join(format!("{name}.log.csv"))).unwrap();
        let mut lines = log.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let column = header.iter().position(|&h| h == "log_likelihood").unwrap();
        lines
            .map(|l| !l.split(',').nth(column).unwrap().is_empty())
            .collect()
    };
    let mut last_only = vec![false; 12];
    last_only[11] = true;
    assert_eq!(logged("final", "final"), last_only);
    let ends: Vec<bool> = (0..12).map(|g| g % 4 == 3).collect();
    assert_eq!(logged("each", "each"), ends);
    let out = vkem()
        .arg("reconstruct")
        .arg(&proj)
        .arg("-o")
        .arg(dir.join("bad"))
        .args(["--subsets", "4", "--log-likelihood", "sometimes"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--log-likelihood \"sometimes\""),
        "{stderr}"
    );
    assert!(!dir.join("bad.raw").exists());
}

/// `--geometry FILE`: the vectors of a projection file's own circular
/// geometry (ASTRA's 12 numbers per view, with a centre offset) give the
/// volume its sidecar gives, byte for byte; ASTRA's own ray convention too
/// (the same line integrals), which attenuation then refuses; a per-view
/// shift is refused naming the view.
#[test]
fn per_view_vectors_of_the_circular_orbit_give_its_volume() {
    let dir = scratch("vectors");
    let proj = dir.join("proj");
    let out = vkem()
        .args(["simulate", "-o"])
        .arg(&proj)
        .args([
            "--detector",
            "12,8",
            "--angles",
            "10",
            "--center-offset",
            "0.05,0",
        ])
        .output()
        .unwrap();
    check("simulate", &out);
    let (geometry, _) = vkem::io::read_projections(&proj).unwrap();
    let vectors = vkem::model::vectors::ViewVectors::of(&geometry);
    let write = |name: &str, flip_rays: bool, shift_view: Option<usize>| {
        let mut text = String::from("# ray, detector centre, u, v\n");
        for (k, v) in vectors.views.iter().enumerate() {
            let mut v = *v;
            if flip_rays {
                v.ray = v.ray.map(|x| -x);
            }
            if shift_view == Some(k) {
                v.centre[0] += 0.5 * v.u[0];
                v.centre[1] += 0.5 * v.u[1];
            }
            let row: Vec<String> = v.to_row().iter().map(|x| format!("{x:e}")).collect();
            text.push_str(&(row.join(" ") + "\n"));
        }
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let run = |name: &str, extra: &[&std::ffi::OsStr]| {
        vkem()
            .arg("reconstruct")
            .arg(&proj)
            .arg("-o")
            .arg(dir.join(name))
            .args(["--iterations", "3", "--validate"])
            .args(extra)
            .output()
            .unwrap()
    };
    check("sidecar", &run("plain", &[]));
    let same = write("same.txt", false, None);
    check(
        "vectors",
        &run("vectors", &["--geometry".as_ref(), same.as_os_str()]),
    );
    let astra = write("astra.txt", true, None);
    check(
        "astra",
        &run("astra", &["--geometry".as_ref(), astra.as_os_str()]),
    );
    let plain = std::fs::read(dir.join("plain.raw")).unwrap();
    assert_eq!(plain, std::fs::read(dir.join("vectors.raw")).unwrap());
    assert_eq!(plain, std::fs::read(dir.join("astra.raw")).unwrap());
    let refused = |out: std::process::Output, says: &str| {
        assert!(!out.status.success());
        let text = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(text.contains(says), "{text}");
    };
    // A per-view shift runs on the views' frames, and the log says why.
    let shifted = write("shifted.txt", false, Some(6));
    let out = run("shifted", &["--geometry".as_ref(), shifted.as_os_str()]);
    check("shifted", &out);
    let log = String::from_utf8_lossy(&out.stdout);
    assert!(
        log.contains("per-view geometry (view 6: the detector centre")
            && log.contains("step aside"),
        "{log}"
    );
    refused(
        run(
            "shifted-ac",
            &[
                "--geometry".as_ref(),
                shifted.as_os_str(),
                "--collimator".as_ref(),
                "0.01,0.01".as_ref(),
                "--radius".as_ref(),
                "2".as_ref(),
            ],
        ),
        "a per-view geometry runs without --attenuation and --collimator",
    );
    refused(
        run(
            "astra-ac",
            &[
                "--geometry".as_ref(),
                astra.as_os_str(),
                "--collimator".as_ref(),
                "0.01,0.01".as_ref(),
                "--radius".as_ref(),
                "2".as_ref(),
            ],
        ),
        "its rays run against vkem's e_d",
    );
    refused(
        run(
            "both",
            &[
                "--geometry".as_ref(),
                same.as_os_str(),
                "--angles".as_ref(),
                "10".as_ref(),
            ],
        ),
        "not with --angles",
    );
}

/// `simulate --geometry` of tilted, shifted views and `reconstruct
/// --geometry` of them: the reconstruction with the views is closer to the
/// truth than the one that takes the nominal circular orbit, and `project
/// --geometry` of it gives back the data it was fitted to.
#[test]
fn tilted_and_shifted_views_reconstruct_from_the_command_line() {
    let dir = scratch("tilted-views");
    let phantom = write_text(&dir, "blob.txt", "0.45 0.35 0.4 0.15 -0.1 0.1 20 1\n");
    let mut text = String::new();
    let (du, m) = (2.0 / 24.0, 24);
    for k in 0..m {
        // A rotation axis tilted by 0.12 rad towards the detector's v, and
        // per-view shifts of up to a pixel and a half.
        let theta = std::f64::consts::TAU * f64::from(k) / f64::from(m);
        let (s, c) = theta.sin_cos();
        let phi: f64 = 0.12;
        let ray = [-s * phi.cos(), c * phi.cos(), phi.sin()];
        let u = [du * c, du * s, 0.0];
        let v = [du * s * phi.sin(), -du * c * phi.sin(), du * phi.cos()];
        let shift = 1.5 * (theta * 3.0).sin();
        let centre = [shift * u[0], shift * u[1], 0.5 * shift * v[2]];
        let row: Vec<String> = [ray, centre, u, v]
            .iter()
            .flatten()
            .map(|x| format!("{x:e}"))
            .collect();
        text.push_str(&(row.join(" ") + "\n"));
    }
    let vectors = write_text(&dir, "tilted.txt", &text);
    let scan = dir.join("scan");
    let truth = dir.join("truth");
    let out = vkem()
        .args(["simulate", "-o"])
        .arg(&scan)
        .arg("--phantom")
        .arg(&phantom)
        .args(["--detector", "24,24", "--geometry"])
        .arg(&vectors)
        .arg("--truth")
        .arg(&truth)
        .output()
        .unwrap();
    check("simulate --geometry", &out);
    let (_, truth_values) = vkem::io::read_volume(&truth.with_extension("raw")).unwrap();
    let run = |name: &str, extra: &[&std::ffi::OsStr]| {
        let out = vkem()
            .arg("reconstruct")
            .arg(&scan)
            .arg("-o")
            .arg(dir.join(name))
            .args(["--iterations", "12", "--validate"])
            .args(extra)
            .output()
            .unwrap();
        check(name, &out);
        let (_, values) = vkem::io::read_volume(&dir.join(name).with_extension("raw")).unwrap();
        let err: f64 = values
            .iter()
            .zip(&truth_values)
            .map(|(a, b)| f64::from(a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        (err, String::from_utf8_lossy(&out.stdout).into_owned())
    };
    let (nominal, _) = run("nominal", &[]);
    let (views, log) = run("views", &["--geometry".as_ref(), vectors.as_os_str()]);
    eprintln!("L2 error against the truth: nominal orbit {nominal:.4}, per-view {views:.4}");
    assert!(log.contains("per-view geometry (view 0"), "{log}");
    assert!(
        views < 0.7 * nominal,
        "the views' reconstruction ({views:.4}) is not clearly closer to the truth than the \
         nominal orbit's ({nominal:.4})"
    );
    let fitted = dir.join("fitted");
    let out = vkem()
        .arg("project")
        .arg(dir.join("views"))
        .arg("-o")
        .arg(&fitted)
        .arg("--like")
        .arg(&scan)
        .arg("--geometry")
        .arg(&vectors)
        .output()
        .unwrap();
    check("project --geometry", &out);
    let (mean, n) = mean_relative_error_where_bright(
        &projection_values(&scan),
        &projection_values(&fitted),
        0.3,
    );
    eprintln!(
        "project --geometry of the reconstruction: mean relative error {mean:.4} over {n} rays"
    );
    assert!(n > 1000 && mean < 0.1, "{mean} over {n}");
}

/// `reconstruct --prior rdp --beta B` from the command line: the log adds
/// the prior's value and the objective, the sidecar records the prior, the
/// estimate is smoother than without it, and bad parameters are named.
#[test]
fn map_with_a_prior_runs_from_the_command_line() {
    let dir = scratch("map-prior");
    let scan = simulated_scan(
        &dir,
        &[
            "--detector",
            "24,24",
            "--angles",
            "24",
            "--psnr",
            "25",
            "--seed",
            "4",
        ],
    );
    let run = |name: &str, extra: &[&str]| {
        let out = vkem()
            .arg("reconstruct")
            .arg(&scan)
            .arg("-o")
            .arg(dir.join(name))
            .args(["--iterations", "6", "--subsets", "4", "--validate"])
            .args(extra)
            .output()
            .unwrap();
        (out, dir.join(name))
    };
    let roughness = |p: &std::path::Path| {
        let (lattice, v) = vkem::io::read_volume(&p.with_extension("raw")).unwrap();
        let nx = lattice.dims[0] as usize;
        v.chunks(nx)
            .map(|row| {
                row.windows(2)
                    .map(|w| f64::from(w[1] - w[0]).powi(2))
                    .sum::<f64>()
            })
            .sum::<f64>()
    };
    let (out, plain) = run("plain", &[]);
    check("plain", &out);
    // The prior every MAP run below takes.
    let rdp = ["--prior", "rdp", "--beta", "0.02", "--rdp-epsilon", "0.01"];
    let with_rdp = |more: &[&'static str]| -> Vec<&'static str> { [&rdp[..], more].concat() };
    let (out, map) = run("map", &rdp);
    check("map", &out);
    let log = String::from_utf8_lossy(&out.stdout);
    assert!(
        log.contains("--prior rdp --beta 0.02: MAP (gamma 2"),
        "{log}"
    );
    let csv = std::fs::read_to_string(map.with_extension("log.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let last: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    let objective: f64 = last[column("objective")].parse().unwrap();
    let prior: f64 = last[column("prior_value")].parse().unwrap();
    let ll: f64 = last[column("log_likelihood")].parse().unwrap();
    assert!(prior > 0.0 && (objective - (ll - 0.02 * prior)).abs() <= 1e-6 * ll.abs());
    let sidecar = std::fs::read_to_string(map.with_extension("json")).unwrap();
    assert!(
        sidecar.contains("\"rdp\"") && sidecar.contains("\"name\": \"osl\""),
        "{sidecar}"
    );
    let (smooth, noisy) = (roughness(&map), roughness(&plain));
    eprintln!("roughness: MAP {smooth:.4e}, OSEM {noisy:.4e}");
    assert!(smooth < 0.8 * noisy, "MAP {smooth} against OSEM {noisy}");
    let refused = |extra: &[&str], says: &str| {
        let (out, _) = run("bad", extra);
        assert!(!out.status.success());
        let text = String::from_utf8_lossy(&out.stderr);
        assert!(text.contains(says), "{text}");
    };
    // BSREM from the command line: its objective rises at every full
    // iteration (the log's rows that have it).
    let (out, bsrem) = run(
        "bsrem",
        &with_rdp(&["--algorithm", "bsrem", "--relaxation", "0.5"]),
    );
    check("bsrem", &out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("--algorithm bsrem: relaxed steps"));
    let csv = std::fs::read_to_string(bsrem.with_extension("log.csv")).unwrap();
    let objectives: Vec<f64> = csv
        .lines()
        .skip(1)
        .filter_map(|l| {
            l.split(',')
                .nth(column("objective"))
                .and_then(|v| v.parse().ok())
        })
        .collect();
    assert!(!objectives.is_empty(), "{csv}");
    for w in objectives.windows(2) {
        assert!(w[1] >= w[0] - 1e-7 * w[0].abs(), "{objectives:?}");
    }
    // A stopping rule: the run stops before its 6 iterations, and says so.
    let (out, stopped) = run("stopped", &["--stop-when", "objective:1e-2"]);
    check("stop-when", &out);
    let log = String::from_utf8_lossy(&out.stdout);
    assert!(
        log.contains("stopped after ") && log.contains("of 6 iterations"),
        "{log}"
    );
    let sidecar = std::fs::read_to_string(stopped.with_extension("json")).unwrap();
    assert!(
        sidecar.contains("\"stopped\": \"stopped after"),
        "{sidecar}"
    );
    // OSL by name is the EM update with the prior, to the bit.
    let (out, osl) = run("osl", &with_rdp(&["--algorithm", "osl"]));
    check("osl", &out);
    let values = |p: &std::path::Path| vkem::io::read_volume(&p.with_extension("raw")).unwrap();
    assert_eq!(values(&osl).1, values(&map).1);
    // The post-filter: the output is the Gaussian of the unfiltered one.
    let (out, filtered) = run("filtered", &["--post-filter", "0.2"]);
    check("post-filter", &out);
    let (lattice, unfiltered) = values(&plain);
    let expect = vkem::model::post_filter::gaussian(&lattice, &unfiltered, 0.2).unwrap();
    assert_eq!(values(&filtered).1, expect);
    let sidecar = std::fs::read_to_string(filtered.with_extension("json")).unwrap();
    assert!(sidecar.contains("\"post_filter_fwhm\": 0.2"), "{sidecar}");
    refused(&["--post-filter", "0"], "must be a positive length");
    refused(&["--algorithm", "osl"], "needs --prior");
    // The estimate-change rule, with the objective's: the first to fire.
    let (out, _) = run("change", &["--stop-when", "objective:1e-12,change:0.05"]);
    check("stop-when change", &out);
    let log = String::from_utf8_lossy(&out.stdout);
    assert!(
        log.contains("the estimate changed by") && log.contains("--stop-when change:0.05"),
        "{log}"
    );
    refused(&["--stop-when", "size:1e-3"], "is not a rule");
    refused(
        &["--stop-when", "change:1e-3,change:1e-4"],
        "change is given twice",
    );
    refused(
        &["--stop-when", "objective:-1"],
        "must be a positive number",
    );
    refused(&["--beta", "1"], "--prior");
    refused(
        &["--algorithm", "bsrem", "--relaxation", "1.5"],
        "relaxation = 1.5",
    );
    refused(&["--prior", "rdp", "--beta=-1"], "beta = -1");
    refused(
        &["--prior", "quadratic", "--beta", "1", "--slabs", "2"],
        "a prior",
    );
}

/// `simulate --phantom blobs` writes the exact Gaussian line integrals (to
/// f32), its truth is the blobs' density, and the forward projection of
/// that truth is close to the data (a smooth object, sampled finely).
#[test]
fn blob_phantoms_simulate_their_exact_integrals() {
    use vkem::model::blobs::Blobs;
    let dir = scratch("blobs");
    let file = write_text(&dir, "b.txt", "0 0 0 0.25 1\n0.3 -0.2 0.1 0.1 0.5\n");
    let scan = dir.join("scan");
    let truth = dir.join("truth");
    let out = vkem()
        .args(["simulate", "-o"])
        .arg(&scan)
        .arg("--phantom")
        .arg(format!("blobs:{}", file.display()))
        .args(["--detector", "24,20", "--angles", "8", "--truth"])
        .arg(&truth)
        .output()
        .unwrap();
    check("simulate blobs", &out);
    let blobs = Blobs::parse(&std::fs::read_to_string(&file).unwrap(), "b.txt").unwrap();
    let (geometry, data) = vkem::io::read_projections(&scan).unwrap();
    let blobs = vkem::model::objects::TestObject::Blobs(blobs);
    let exact = blobs.project(&geometry, 1);
    for (d, e) in data.iter().zip(&exact) {
        assert_eq!(*d, *e as f32);
    }
    let (lattice, t) = vkem::io::read_volume(&truth.with_extension("raw")).unwrap();
    let expect = blobs.sample(&lattice);
    assert!(t.iter().zip(&expect).all(|(a, b)| *a == *b as f32));
    let fitted = project_like(&dir, "fitted", &truth, &scan, &[]);
    let (mean, n) = mean_relative_error_where_bright(&data, &fitted, 0.2);
    eprintln!(
        "forward projection of the blobs' truth: mean relative error {mean:.4} over {n} rays"
    );
    assert!(n > 500 && mean < 0.02, "{mean} over {n}");
    let out = vkem()
        .args(["simulate", "-o"])
        .arg(dir.join("bad"))
        .args(["--phantom", "blobs", "--mu-phantom", "shepp-logan"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr)
        .contains("have precise integrals for the plain line integrals only"));
    // The Marschner-Lobb signal: its Gauss-Legendre integrals, and a
    // truth that projects close to them (smooth, sampled finely).
    let ml_scan = dir.join("ml");
    let ml_truth = dir.join("ml-truth");
    let out = vkem()
        .args(["simulate", "-o"])
        .arg(&ml_scan)
        .args([
            "--phantom",
            "marschner-lobb",
            "--detector",
            "48,48",
            "--angles",
            "6",
        ])
        .arg("--truth")
        .arg(&ml_truth)
        .output()
        .unwrap();
    check("simulate marschner-lobb", &out);
    let (geometry, data) = vkem::io::read_projections(&ml_scan).unwrap();
    let exact =
        vkem::model::objects::TestObject::MarschnerLobb(Default::default()).project(&geometry, 1);
    for (d, e) in data.iter().zip(&exact) {
        assert_eq!(*d, *e as f32);
    }
    let fitted = project_like(&dir, "ml-fitted", &ml_truth, &ml_scan, &[]);
    let (mean, n) = mean_relative_error_where_bright(&data, &fitted, 0.2);
    eprintln!("forward projection of the Marschner-Lobb truth: {mean:.4} over {n} rays");
    assert!(n > 2000 && mean < 0.03, "{mean} over {n}");
}

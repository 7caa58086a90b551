//! Bad input gets a clear error naming the file, field, value or limit.

use crate::common::*;
use std::path::Path;
use vkem::engine::Engine;
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};

fn write(path: &Path, json: &str, values: &[f32]) {
    std::fs::write(path.with_extension("json"), json).unwrap();
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path.with_extension("raw"), bytes).unwrap();
}

fn error_of(path: &Path) -> String {
    match vkem::io::read_projections(path) {
        Ok(_) => panic!("{} was accepted", path.display()),
        Err(e) => format!("{e:#}"),
    }
}

const GOOD: &str = r#"{"kind": "projections", "shape": [2, 1, 3], "angles": [0, 1.5],
    "pixel_size": [0.1, 0.1]}"#;

/// Negative data are refused with their position, or clamped to 0 and
/// counted when the user asks; NaN is refused either way.
#[test]
fn negative_data_are_refused_or_clamped_on_request() {
    use vkem::io::{read_projections_with, NegativeData};
    let dir = scratch("negatives");
    let path = dir.join("neg");
    // Shape [M, Nv, Nu] = [2, 1, 3]: index 3 is pixel 0, row 0, angle 1.
    write(&path, GOOD, &[1.0, 2.0, 0.0, -0.5, 3.0, -2.0]);
    let msg = format!(
        "{:#}",
        read_projections_with(&path, NegativeData::Reject).unwrap_err()
    );
    assert!(
        msg.contains("2 values are negative")
            && msg.contains("the first is -0.5 at index 3 (pixel 0, row 0, angle 1)")
            && msg.contains("--clamp-negative"),
        "{msg}"
    );
    let (_, data, clamped) = read_projections_with(&path, NegativeData::Clamp).unwrap();
    assert_eq!(clamped, 2);
    assert_eq!(data, [1.0, 2.0, 0.0, 0.0, 3.0, 0.0]);
    write(&path, GOOD, &[1.0, f32::NAN, 0.0, -0.5, 3.0, -2.0]);
    let msg = format!(
        "{:#}",
        read_projections_with(&path, NegativeData::Clamp).unwrap_err()
    );
    assert!(msg.contains("NaN"), "{msg}");
}

/// A sidecar with a million angles over a file of six values: refused by
/// the size check before anything is read, not by running out of memory.
#[test]
fn a_huge_angle_list_over_a_short_file_is_refused() {
    let dir = scratch("huge-angles");
    let n = 1_000_000;
    let angles: Vec<String> = (0..n).map(|k| format!("{}", k as f64 * 1e-6)).collect();
    let json = format!(
        r#"{{"kind": "projections", "shape": [{n}, 1, 3], "angles": [{}], "pixel_size": [0.1, 0.1]}}"#,
        angles.join(",")
    );
    let path = dir.join("many");
    write(&path, &json, &[1.0; 6]);
    let msg = error_of(&path);
    assert!(
        msg.contains("holds 24 bytes but the header's shape needs 12000000"),
        "{msg}"
    );
}

#[test]
fn projection_files_round_trip() {
    let dir = scratch("roundtrip");
    let geometry = ParallelBeam {
        angles: vec![0.0, 0.5, 2.0],
        nu: 4,
        nv: 2,
        pixel_size: [0.1, 0.2],
        center_offset: [0.01, -0.02],
    };
    let data: Vec<f32> = (0..geometry.len()).map(|i| i as f32 * 0.25).collect();
    vkem::io::write_projections(&dir.join("p"), &geometry, &data, "test", None).unwrap();
    let (g, d) = vkem::io::read_projections(&dir.join("p.json")).unwrap();
    assert_eq!(g, geometry);
    assert_eq!(d, data);
    let lattice = Lattice::centred(LatticeKind::Bcc, [3, 4, 5], 0.3).unwrap();
    let vol: Vec<f32> = (0..lattice.len()).map(|i| i as f32).collect();
    vkem::io::write_volume(&dir.join("v"), &lattice, &vol, "test", None).unwrap();
    let (l, v) = vkem::io::read_volume(&dir.join("v.raw")).unwrap();
    assert_eq!(l.kind, lattice.kind);
    assert_eq!(l.dims, lattice.dims);
    assert_eq!(v, vol);
}

#[test]
fn names_with_dots_keep_them() {
    use vkem::io::{pair_paths, sibling};
    let (raw, json) = pair_paths(Path::new("out/run-0.5"));
    assert_eq!(raw, Path::new("out/run-0.5.raw"));
    assert_eq!(json, Path::new("out/run-0.5.json"));
    assert_eq!(
        sibling(Path::new("a.b.raw"), ".log.csv"),
        Path::new("a.b.log.csv")
    );
    assert_eq!(pair_paths(Path::new("x.json")).0, Path::new("x.raw"));
}

#[test]
fn malformed_projection_files_are_rejected_with_their_reason() {
    let dir = scratch("bad");
    let cases: &[(&str, &str, usize, f32, &str)] = &[
        ("size", GOOD, 5, 1.0, "needs 24"),
        (
            "noangles",
            r#"{"kind": "projections", "shape": [2, 1, 3], "pixel_size": [0.1, 0.1]}"#,
            6,
            1.0,
            "missing field \"angles\"",
        ),
        (
            "zeroangles",
            r#"{"kind": "projections", "shape": [0, 1, 3], "angles": [], "pixel_size": [0.1, 0.1]}"#,
            0,
            1.0,
            "\"shape\"[0] = 0",
        ),
        (
            "emptyangles",
            r#"{"kind": "projections", "shape": [1, 1, 3], "angles": [], "pixel_size": [0.1, 0.1]}"#,
            3,
            1.0,
            "\"angles\" is empty",
        ),
        (
            "pitch",
            r#"{"kind": "projections", "shape": [2, 1, 3], "angles": [0, 1], "pixel_size": [0.1, -2]}"#,
            6,
            1.0,
            "\"pixel_size\"[1] = -2",
        ),
        (
            "type",
            r#"{"kind": "projections", "shape": [2, 1, 3], "angles": [0, "x"], "pixel_size": [0.1, 0.1]}"#,
            6,
            1.0,
            "angles[1]",
        ),
        (
            "kind",
            r#"{"kind": "volume", "shape": [2, 1, 3]}"#,
            6,
            1.0,
            "\"kind\" must be \"projections\"",
        ),
        ("json", "{not json", 6, 1.0, "not valid JSON"),
        (
            "nan",
            GOOD,
            6,
            f32::NAN,
            "NaN or infinite; the first is NaN at index 0",
        ),
        ("inf", GOOD, 6, f32::INFINITY, "NaN or infinite"),
        ("negative", GOOD, 6, -1.0, "negative"),
        (
            "count",
            r#"{"kind": "projections", "shape": [3, 1, 3], "angles": [0, 1], "pixel_size": [0.1, 0.1]}"#,
            9,
            1.0,
            "has 2 entries but \"shape\"[0] = 3",
        ),
        (
            "huge",
            r#"{"kind": "projections", "shape": [100000, 100000, 100000], "angles": [0], "pixel_size": [0.1, 0.1]}"#,
            1,
            1.0,
            "limit",
        ),
    ];
    for (name, json, n, first, expect) in cases {
        let path = dir.join(name);
        let mut values = vec![1.0f32; *n];
        if let Some(v) = values.first_mut() {
            *v = *first;
        }
        write(&path, json, &values);
        let msg = error_of(&path);
        assert!(
            msg.contains(expect),
            "case {name}: message {msg:?} lacks {expect:?}"
        );
        assert!(
            msg.contains(name),
            "case {name}: message {msg:?} does not name the file"
        );
    }
}

#[test]
fn bad_geometry_and_steps_are_rejected() {
    let lattice = Lattice::centred(LatticeKind::Cc, [4, 4, 4], 0.1).unwrap();
    let g = ParallelBeam {
        angles: vec![0.0],
        nu: 4,
        nv: 4,
        pixel_size: [0.1, 0.1],
        center_offset: [0.0, 0.0],
    };
    for dt in [0.0, -1.0, f64::NAN] {
        let e = Sampling::new(g.clone(), lattice.clone(), dt).unwrap_err();
        assert!(format!("{e}").contains("step dt"), "{e}");
    }
    let e = Sampling::new(g.clone(), lattice.clone(), 1e-9).unwrap_err();
    assert!(format!("{e}").contains("samples per ray"), "{e}");
    let e = Sampling::new(
        ParallelBeam {
            angles: vec![],
            ..g.clone()
        },
        lattice.clone(),
        0.1,
    )
    .unwrap_err();
    assert!(format!("{e}").contains("at least one angle"), "{e}");
    let e = Sampling::new(
        ParallelBeam {
            pixel_size: [0.0, 0.1],
            ..g.clone()
        },
        lattice.clone(),
        0.1,
    )
    .unwrap_err();
    assert!(format!("{e}").contains("du"), "{e}");
    let e = Lattice::centred(LatticeKind::Bcc, [4, 0, 4], 0.1).unwrap_err();
    assert!(format!("{e}").contains("positive"), "{e}");
    let huge = ParallelBeam {
        angles: vec![0.0; 1000],
        nu: 100_000,
        nv: 100_000,
        ..g.clone()
    };
    let e = huge.validate().unwrap_err();
    assert!(format!("{e}").contains("beyond the limit"), "{e}");
    let e = Lattice::centred(LatticeKind::Cc, [100_000, 100_000, 100_000], 0.1).unwrap_err();
    assert!(format!("{e}").contains("beyond the limit"), "{e}");
    let e = Lattice::for_box(LatticeKind::Cc, 2.0, 2.0, 1e-5).unwrap_err();
    assert!(format!("{e}").contains("limit"), "{e}");
    let e = Lattice::centred(LatticeKind::Bcc, [4, 4, 4], -0.1).unwrap_err();
    assert!(format!("{e}").contains("spacing"), "{e}");
}

#[test]
fn problems_beyond_device_limits_fail_before_allocation() {
    let device = device();
    let limits = device.info.limits;
    let g = ParallelBeam {
        angles: vec![0.0],
        nu: 4,
        nv: 4,
        pixel_size: [0.1, 0.1],
        center_offset: [0.0, 0.0],
    };
    let too_long = Lattice::centred(
        LatticeKind::Cc,
        [limits.max_image_dimension3_d + 1, 1, 1],
        0.1,
    )
    .unwrap();
    let s = Sampling::new(g.clone(), too_long, 50.0).unwrap();
    let e = Engine::new(&device, s)
        .err()
        .expect("accepted an oversized image");
    assert!(format!("{e}").contains("maxImageDimension3D"), "{e}");

    // A detector wider than one 3D image (projection sets are images).
    let wide = ParallelBeam {
        nu: limits.max_image_dimension3_d + 1,
        ..g.clone()
    };
    let lattice = Lattice::centred(LatticeKind::Cc, [4, 4, 4], 0.1).unwrap();
    let s = Sampling::new(wide, lattice, 0.05).unwrap();
    let e = Engine::new(&device, s)
        .err()
        .expect("accepted an oversized projection set");
    let e = format!("{e}");
    assert!(e.contains("maxImageDimension3D") && e.contains("Nu"), "{e}");

    // Data of the wrong length.
    let lattice = Lattice::centred(LatticeKind::Cc, [4, 4, 4], 0.1).unwrap();
    let g = ParallelBeam {
        angles: vec![0.0],
        nu: 4,
        nv: 4,
        pixel_size: [0.1, 0.1],
        center_offset: [0.0, 0.0],
    };
    let mut engine = Engine::new(&device, Sampling::new(g, lattice, 0.05).unwrap()).unwrap();
    let e = engine.forward(&[1.0; 10]).unwrap_err();
    assert!(
        format!("{e}").contains("10 values given, 64 expected"),
        "{e}"
    );
    let settings = vkem::engine::MlemSettings::default();
    let mut y = vec![1.0; 16];
    y[3] = f32::NAN;
    let e = engine.reconstruct(&y, &settings, |_, _| {}).err().unwrap();
    assert!(format!("{e}").contains("index 3"), "{e}");
    drop(engine);
    assert_clean(&device);
}

/// Every format round-trips bit for bit with its metadata; a truncated or
/// corrupted file, or one whose shape disagrees with its sidecar, is refused.
#[test]
fn every_format_round_trips_and_damage_is_detected() {
    let dir = scratch("formats");
    let lattice = Lattice::centred(LatticeKind::Bcc, [5, 3, 4], 0.3).unwrap();
    let mut rng = Rng::new(12);
    // Values that exercise every bit: tiny, huge, negative zero, subnormal.
    let mut vol = rng.values(lattice.len(), -3.0, 3.0);
    vol[0] = -0.0;
    vol[1] = f32::MIN_POSITIVE / 8.0;
    vol[2] = 3.0e38;
    let geometry = ParallelBeam {
        angles: vec![0.0, 0.25, 2.5],
        nu: 6,
        nv: 2,
        pixel_size: [0.1, 0.2],
        center_offset: [0.01, 0.0],
    };
    let proj = rng.values(geometry.len(), 0.0, 5.0);
    for ext in ["raw", "tif", "slices", "exr"] {
        let vpath = dir.join(format!("vol.{ext}"));
        let (data, json) = vkem::io::write_volume(&vpath, &lattice, &vol, "t", None).unwrap();
        assert!(data.exists() && json.exists(), "{ext}");
        let (l, v) = vkem::io::read_volume(&json).unwrap();
        assert_eq!(l, lattice, "{ext}");
        assert_eq!(
            v.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            vol.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            "{ext}: not bit-exact"
        );
        let ppath = dir.join(format!("proj.{ext}"));
        vkem::io::write_projections(&ppath, &geometry, &proj, "t", None).unwrap();
        let (g, p) = vkem::io::read_projections(&ppath).unwrap();
        assert_eq!(g, geometry, "{ext}");
        assert_eq!(p, proj, "{ext}");

        // Truncate the data: a clear error naming the file.
        if ext != "slices" {
            let bytes = std::fs::read(&data).unwrap();
            std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
            let e = format!("{:#}", vkem::io::read_volume(&json).unwrap_err());
            assert!(e.contains("vol"), "{ext}: {e}");
            // Garbage of the same length (raw has no structure to check:
            // any finite bytes are data).
            if ext != "raw" {
                std::fs::write(&data, vec![0x5a; bytes.len()]).unwrap();
                assert!(
                    vkem::io::read_volume(&json).is_err(),
                    "{ext}: garbage accepted"
                );
            }
        } else {
            std::fs::remove_file(vkem::io::slice_file(&data, 2)).unwrap();
            let e = format!("{:#}", vkem::io::read_volume(&json).unwrap_err());
            assert!(e.contains("slice-00002.tif"), "{e}");
        }
    }
    // A TIFF whose pages disagree with the sidecar's shape.
    let (_, json) = vkem::io::write_volume(&dir.join("a.tif"), &lattice, &vol, "t", None).unwrap();
    let text = std::fs::read_to_string(&json)
        .unwrap()
        .replace("\"shape\": [\n    4,", "\"shape\": [\n    3,");
    std::fs::write(&json, text).unwrap();
    let e = format!("{:#}", vkem::io::read_volume(&json).unwrap_err());
    assert!(e.contains("more pages"), "{e}");
    // A sidecar that points outside its folder.
    std::fs::write(
        dir.join("evil.json"),
        r#"{"kind": "volume", "lattice": "cc", "shape": [1, 1, 1], "spacing": 1, "origin": [0, 0, 0],
            "data": {"format": "raw", "file": "../etc/passwd"}}"#,
    )
    .unwrap();
    let e = format!(
        "{:#}",
        vkem::io::read_volume(&dir.join("evil.json")).unwrap_err()
    );
    assert!(e.contains("plain file name"), "{e}");
}

#[test]
fn a_truth_on_another_lattice_is_refused() {
    let dir = scratch("truth");
    let cc = Lattice::centred(LatticeKind::Cc, [4, 4, 4], 0.5).unwrap();
    let bcc = Lattice::centred(LatticeKind::Bcc, [4, 4, 4], 0.5).unwrap();
    let wider = Lattice::centred(LatticeKind::Cc, [4, 4, 4], 0.6).unwrap();
    let taller = Lattice::centred(LatticeKind::Cc, [4, 4, 5], 0.5).unwrap();
    vkem::io::write_volume(&dir.join("t"), &cc, &vec![1.0; cc.len()], "t", None).unwrap();
    assert!(vkem::io::read_volume_on(&dir.join("t"), &cc, "--truth").is_ok());
    for other in [bcc, wider, taller] {
        let e = format!(
            "{:#}",
            vkem::io::read_volume_on(&dir.join("t"), &other, "--truth").unwrap_err()
        );
        assert!(
            e.contains("--truth") && e.contains("but the reconstruction is on"),
            "{e}"
        );
    }
}

/// Hostile files: truncations and byte flips of every format and of the
/// sidecars give errors (or, where the damage is harmless, data of the
/// declared shape), never a panic or an out-of-memory abort.
#[test]
fn damaged_files_never_panic() {
    let dir = scratch("hostile");
    let lattice = Lattice::centred(LatticeKind::Cc, [6, 5, 4], 0.3).unwrap();
    let vol = Rng::new(77).values(lattice.len(), 0.0, 2.0);
    let mut rng = Rng::new(99);
    for ext in ["raw", "tif", "exr"] {
        let (data, json) =
            vkem::io::write_volume(&dir.join(format!("v.{ext}")), &lattice, &vol, "t", None)
                .unwrap();
        let original = std::fs::read(&data).unwrap();
        let sidecar = std::fs::read(&json).unwrap();
        for trial in 0..60 {
            let mut bytes = original.clone();
            if trial % 3 == 0 {
                bytes.truncate((rng.uniform() * bytes.len() as f64) as usize);
            } else {
                for _ in 0..1 + trial % 7 {
                    let i = (rng.uniform() * bytes.len() as f64) as usize % bytes.len();
                    bytes[i] = (rng.next_u64() & 0xff) as u8;
                }
            }
            std::fs::write(&data, &bytes).unwrap();
            if let Ok((l, v)) = vkem::io::read_volume(&json) {
                assert_eq!(v.len(), l.len(), "{ext} trial {trial}");
                assert!(v.iter().all(|x| x.is_finite()));
            }
        }
        std::fs::write(&data, &original).unwrap();
        for trial in 0..60 {
            let mut text = sidecar.clone();
            if trial % 2 == 0 {
                text.truncate((rng.uniform() * text.len() as f64) as usize);
            } else {
                let i = (rng.uniform() * text.len() as f64) as usize % text.len();
                text[i] = b"0123456789-+.e,[]{}\":x "[rng.next_u64() as usize % 23];
            }
            std::fs::write(&json, &text).unwrap();
            let _ = vkem::io::read_volume(&json);
            let _ = vkem::io::read_projections(&json);
        }
        std::fs::write(&json, &sidecar).unwrap();
    }
    // A sidecar that declares an enormous shape for a small file.
    std::fs::write(
        dir.join("big.json"),
        r#"{"kind": "volume", "lattice": "cc", "shape": [1024, 1024, 2048], "spacing": 1,
            "origin": [0, 0, 0], "data": {"format": "exr", "file": "v.exr"}}"#,
    )
    .unwrap();
    let e = format!(
        "{:#}",
        vkem::io::read_volume(&dir.join("big.json")).unwrap_err()
    );
    assert!(e.contains("the sidecar's shape needs"), "{e}");
}

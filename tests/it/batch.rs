//! `vkem batch` as a user runs it, in child processes with the validation
//! layer on: the same volumes as `vkem reconstruct` bit for bit whether a
//! scan's engine is built, reused or fed from the sensitivity cache (MLEM
//! and OSEM); two shards running at once cover the manifest exactly once;
//! a complete output is skipped, a damaged one redone, and one made for
//! other options kept unless `--overwrite`; a stale cache
//! entry is rebuilt; a bad scan fails alone and the exit status says so.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use crate::common::{check_run as check, scratch};

fn vkem() -> Command {
    let mut c = crate::common::vkem_command();
    c.env("LP_NUM_THREADS", "1");
    c
}

/// `n` small scans of different noise (same geometry) in `dir`.
fn scans(dir: &Path, n: usize) -> Vec<PathBuf> {
    (0..n)
        .map(|i| {
            let p = dir.join(format!("scan{i}"));
            let out = vkem()
                .args(["simulate", "-o"])
                .arg(&p)
                .args(["--detector", "12,12", "--angles", "8", "--psnr", "30"])
                .args(["--seed", &i.to_string()])
                .output()
                .unwrap();
            check("simulate", &out);
            p
        })
        .collect()
}

fn batch(args: &[&str], dir: &Path) -> Output {
    vkem()
        .args(["batch", "--validate", "--cache-dir"])
        .arg(dir.join("cache"))
        .args(args)
        .output()
        .unwrap()
}

/// `vkem batch`'s words for `inputs` into `out_dir` with `options` for
/// every scan.
fn inputs_args(out_dir: &Path, inputs: &[PathBuf], options: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = vec!["--out-dir".into(), out_dir.display().to_string()];
    args.push("--inputs".into());
    args.extend(inputs.iter().map(|p| p.display().to_string()));
    args.push("--".into());
    args.extend(options.iter().map(|s| s.to_string()));
    args
}

fn summary(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn field<'a>(rows: &'a Value, key: &str) -> Vec<&'a Value> {
    rows["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| &r[key])
        .collect()
}

fn bytes(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn batch_volumes_equal_reconstructs_whether_built_reused_or_cached() {
    let dir = scratch("batch-equal");
    let inputs = scans(&dir, 3);
    for (name, options) in [
        ("mlem", vec!["--iterations", "3"]),
        ("osem", vec!["--iterations", "2", "--subsets", "2"]),
        // A stopping rule: each scan stops where its own run would.
        (
            "stopped",
            vec!["--iterations", "60", "--stop-when", "change:0.02"],
        ),
    ] {
        let out_dir = dir.join(name);
        let args = inputs_args(&out_dir, &inputs, &options);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        check("batch", &batch(&args, &dir));
        let first = summary(&out_dir.join("batch-summary.json"));
        // The stopped runs' problem is MLEM's: its sensitivity is cached.
        let setup = if name == "stopped" { "cached" } else { "built" };
        assert_eq!(
            field(&first, "setup"),
            [&Value::from(setup), &"reused".into(), &"reused".into()],
            "{name}"
        );
        // Again, from the cache (--redo: the outputs are complete).
        let redo_dir = dir.join(format!("{name}-redo"));
        let mut redo = vec!["--redo".to_string()];
        redo.extend(inputs_args(&redo_dir, &inputs, &options));
        let redo: Vec<&str> = redo.iter().map(String::as_str).collect();
        check("batch from the cache", &batch(&redo, &dir));
        let again = summary(&redo_dir.join("batch-summary.json"));
        assert_eq!(field(&again, "setup")[0], "cached", "{name}");
        for input in &inputs {
            let stem = input.file_name().unwrap();
            let single = dir.join(format!("{name}-single-{}", stem.to_str().unwrap()));
            let out = vkem()
                .arg("reconstruct")
                .arg(input)
                .arg("-o")
                .arg(&single)
                .args(&options)
                .arg("--validate")
                .output()
                .unwrap();
            check("reconstruct", &out);
            let single = bytes(&single.with_extension("raw"));
            for d in [&out_dir, &redo_dir] {
                let batched = bytes(&d.join(stem).with_extension("raw"));
                assert!(batched == single, "{name} {}: batch differs", d.display());
            }
            if name == "stopped" {
                let sidecar =
                    std::fs::read_to_string(out_dir.join(stem).with_extension("json")).unwrap();
                assert!(
                    sidecar.contains("\"stopped\": \"stopped after"),
                    "{sidecar}"
                );
            }
        }
    }
}

#[test]
fn two_shards_at_once_cover_the_manifest_exactly_once() {
    let dir = scratch("batch-shards");
    let inputs = scans(&dir, 5);
    let manifest = serde_json::json!({
        "options": {"iterations": 2},
        "scans": inputs.iter().map(|p| serde_json::json!({
            "input": p.file_name().unwrap().to_str().unwrap(),
            "output": format!("out/{}", p.file_name().unwrap().to_str().unwrap()),
        })).collect::<Vec<_>>(),
    });
    let path = dir.join("manifest.json");
    std::fs::write(&path, manifest.to_string()).unwrap();
    let m = path.to_str().unwrap();
    // Started together; one of them by Slurm's environment.
    let zero = vkem()
        .args(["batch", m, "--shard", "0/2", "--validate", "--no-cache"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let one = vkem()
        .args(["batch", m, "--validate", "--no-cache"])
        .env("SLURM_ARRAY_TASK_ID", "1")
        .env("SLURM_ARRAY_TASK_COUNT", "2")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    check("shard 0", &zero.wait_with_output().unwrap());
    check("shard 1", &one.wait_with_output().unwrap());
    let mut covered: Vec<u64> = Vec::new();
    for i in 0..2 {
        let s = summary(&dir.join(format!("batch-summary-shard-{i}-of-2.json")));
        assert_eq!(s["failed"], 0);
        covered.extend(field(&s, "index").iter().map(|v| v.as_u64().unwrap()));
    }
    covered.sort();
    assert_eq!(covered, [0, 1, 2, 3, 4]);
    for p in &inputs {
        assert!(dir
            .join("out")
            .join(p.file_name().unwrap())
            .with_extension("json")
            .exists());
    }
}

#[test]
fn complete_outputs_are_skipped_damaged_ones_redone_others_kept_and_bad_scans_fail_alone() {
    let dir = scratch("batch-resume");
    let mut inputs = scans(&dir, 3);
    let out_dir = dir.join("out");
    let run_with = |inputs: &[PathBuf], extra: &[&str]| {
        let mut args = inputs_args(&out_dir, inputs, &["--iterations", "2"]);
        args.splice(0..0, extra.iter().map(|s| s.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = batch(&args, &dir);
        (out, summary(&out_dir.join("batch-summary.json")))
    };
    let run = |inputs: &[PathBuf]| run_with(inputs, &[]);
    let (out, _) = run(&inputs);
    check("batch", &out);
    let good = bytes(&out_dir.join("scan0.raw"));
    // scan0: its values damaged (same size); scan1: its sidecar made for
    // other options; scan2 untouched. A stale cache entry too.
    let mut damaged = good.clone();
    damaged[0] ^= 0x40;
    std::fs::write(out_dir.join("scan0.raw"), &damaged).unwrap();
    let sidecar = out_dir.join("scan1.json");
    let mut header: Value =
        serde_json::from_str(&std::fs::read_to_string(&sidecar).unwrap()).unwrap();
    header["vkem"]["request"]["options"]["iterations"] = 3.into();
    std::fs::write(&sidecar, header.to_string()).unwrap();
    for entry in std::fs::read_dir(dir.join("cache")).unwrap() {
        let p = entry.unwrap().path();
        if p.file_name()
            .unwrap()
            .to_str()
            .unwrap()
            .starts_with("sensitivity-")
        {
            let mut b = bytes(&p);
            let n = b.len();
            b[n - 1] ^= 1;
            std::fs::write(&p, b).unwrap();
        }
    }
    // And a bad scan among them.
    std::fs::write(dir.join("bad.json"), "{\"kind\": \"projections\"}").unwrap();
    inputs.push(dir.join("bad"));
    // Without --overwrite the output made for other options is kept, its
    // scan refused; the damaged output of the same request is redone.
    let before = bytes(&out_dir.join("scan1.raw"));
    let (out, s) = run(&inputs);
    assert!(!out.status.success(), "a failed scan must fail the batch");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("stale or corrupt"), "{stderr}");
    assert_eq!(
        field(&s, "status"),
        [
            &Value::from("done"),
            &"failed".into(),
            &"complete".into(),
            &"failed".into()
        ]
    );
    // The stale entry was rebuilt, not used.
    assert_eq!(field(&s, "setup")[0], "built");
    let error = field(&s, "error")[1].as_str().unwrap();
    assert!(
        error.contains("other options") && error.contains("--overwrite"),
        "{error}"
    );
    assert_eq!(bytes(&out_dir.join("scan1.raw")), before);
    // With it, that one is replaced too.
    let (out, s) = run_with(&inputs, &["--overwrite"]);
    assert!(!out.status.success(), "a failed scan must fail the batch");
    assert_eq!(
        field(&s, "status"),
        [
            &Value::from("complete"),
            &"done".into(),
            &"complete".into(),
            &"failed".into()
        ]
    );
    let error = field(&s, "error")[3].as_str().unwrap();
    assert!(
        error.contains("bad.json") && error.contains("shape"),
        "{error}"
    );
    assert_eq!(bytes(&out_dir.join("scan0.raw")), good);
    let csv = std::fs::read_to_string(out_dir.join("batch-summary.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
}

/// docs/slurm-array.sh as Slurm runs it (its environment for task 3 of
/// 8), with vkem on the PATH; and docs/indexed-job.yaml's shard count is
/// its completions.
#[test]
fn the_slurm_array_script_runs_its_tasks_shard_and_the_indexed_job_agrees() {
    let dir = scratch("batch-slurm");
    let inputs = scans(&dir, 5);
    let manifest = serde_json::json!({
        "options": {"iterations": 1},
        "inputs": ["scan*.json"],
        "out_dir": "out",
    });
    let path = dir.join("manifest.json");
    std::fs::write(&path, manifest.to_string()).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bin = Path::new(env!("CARGO_BIN_EXE_vkem")).parent().unwrap();
    let path_var = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let out = Command::new("bash")
        .arg(root.join("docs/slurm-array.sh"))
        .arg(&path)
        .arg("--validate")
        .env("PATH", path_var)
        .env("LP_NUM_THREADS", "1")
        .env("SLURM_ARRAY_TASK_ID", "3")
        .env("SLURM_ARRAY_TASK_COUNT", "8")
        .env("SLURM_ARRAY_TASK_MIN", "0")
        .env_remove("VKEM_CACHE_DIR")
        .output()
        .unwrap();
    check("docs/slurm-array.sh", &out);
    let s = summary(&dir.join("batch-summary-shard-3-of-8.json"));
    assert_eq!(field(&s, "index"), [&Value::from(3)]);
    let expected = dir.join("out").join(inputs[3].file_name().unwrap());
    assert!(expected.with_extension("json").exists());
    assert!(
        dir.join("vkem-cache").is_dir(),
        "the script's cache beside the manifest"
    );
    let job = std::fs::read_to_string(root.join("docs/indexed-job.yaml")).unwrap();
    let completions = job
        .lines()
        .find_map(|l| l.trim().strip_prefix("completions:"))
        .unwrap()
        .trim();
    assert!(
        job.contains(&format!("\"--shards\", \"{completions}\"")),
        "the Job's --shards must be its completions ({completions})"
    );
    assert!(job.contains("completionMode: Indexed"));
}

/// `--devices` with the test device named twice: two workers, each with
/// its own device and engines, take the scans from one queue; every scan
/// is done once, and the volumes equal a single worker's byte for byte.
#[test]
fn two_workers_share_the_queue_and_give_the_same_volumes() {
    let dir = scratch("batch-workers");
    let inputs = scans(&dir, 4);
    let device = std::env::var("VKEM_TEST_DEVICE").unwrap_or_else(|_| "llvmpipe".into());
    let run = |out: &str, extra: &[&str]| {
        let out_dir = dir.join(out);
        let mut args: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
        args.extend(inputs_args(&out_dir, &inputs, &["--iterations", "2"]));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        check(out, &batch(&args, &dir));
        (
            out_dir.clone(),
            summary(&out_dir.join("batch-summary.json")),
        )
    };
    let devices = format!("{device},{device}");
    let (two, s) = run("two", &["--devices", &devices, "--no-cache"]);
    assert_eq!(s["done"], 4);
    let built = field(&s, "setup").iter().filter(|v| **v == "built").count();
    assert!((1..=2).contains(&built), "one engine per worker: {built}");
    let (one, _) = run("one", &["--no-cache", "--device", &device]);
    for p in &inputs {
        let name = p.file_name().unwrap();
        assert_eq!(
            bytes(&two.join(name).with_extension("raw")),
            bytes(&one.join(name).with_extension("raw"))
        );
    }
}

/// Scans with their own attenuation maps in one batch: a scan whose map
/// differs gets its own engine and its own cached sensitivity (the maps'
/// checksums are part of both keys), one with the same map reuses the
/// engine, and every volume equals its own `vkem reconstruct` bit for bit.
#[test]
fn scans_with_other_attenuation_maps_share_nothing_they_should_not() {
    let dir = scratch("batch-attenuation");
    let inputs = scans(&dir, 3);
    let grid = vkem::model::lattice::Lattice {
        kind: vkem::model::lattice::LatticeKind::Cc,
        dims: [4, 4, 4],
        spacing: 0.5,
        origin: [-0.75, -0.75, -0.75],
    };
    let map = |name: &str, mu: f32| {
        let p = dir.join(name);
        vkem::io::write_volume(&p, &grid, &vec![mu; grid.len()], name, None).unwrap();
        p.file_name().unwrap().to_str().unwrap().to_string()
    };
    let (water, bone) = (map("water", 1.5), map("bone", 3.0));
    let maps = [&water, &bone, &bone];
    let manifest = serde_json::json!({
        "options": {"iterations": 2},
        "scans": inputs.iter().zip(maps).map(|(p, m)| serde_json::json!({
            "input": p.file_name().unwrap().to_str().unwrap(),
            "output": format!("out/{}", p.file_name().unwrap().to_str().unwrap()),
            "options": {"attenuation": dir.join(m).display().to_string()},
        })).collect::<Vec<_>>(),
    });
    let path = dir.join("manifest.json");
    std::fs::write(&path, manifest.to_string()).unwrap();
    let m = path.to_str().unwrap();
    check("batch", &batch(&[m], &dir));
    let s = summary(&dir.join("batch-summary.json"));
    assert_eq!(
        field(&s, "setup"),
        [&Value::from("built"), &"built".into(), &"reused".into()]
    );
    for (input, map) in inputs.iter().zip(maps) {
        let stem = input.file_name().unwrap().to_str().unwrap();
        let single = dir.join(format!("single-{stem}"));
        let out = vkem()
            .arg("reconstruct")
            .arg(input)
            .arg("-o")
            .arg(&single)
            .args(["--iterations", "2", "--validate", "--attenuation"])
            .arg(dir.join(map))
            .output()
            .unwrap();
        check("reconstruct", &out);
        let batched = bytes(&dir.join("out").join(stem).with_extension("raw"));
        assert!(
            batched == bytes(&single.with_extension("raw")),
            "{stem}: batch differs"
        );
    }
    // Again from the cache: each map finds its own sensitivity.
    check("batch from the cache", &batch(&[m, "--redo"], &dir));
    let s = summary(&dir.join("batch-summary.json"));
    assert_eq!(
        field(&s, "setup"),
        [&Value::from("cached"), &"cached".into(), &"reused".into()]
    );
    for input in &inputs {
        let stem = input.file_name().unwrap().to_str().unwrap();
        let batched = bytes(&dir.join("out").join(stem).with_extension("raw"));
        assert!(batched == bytes(&dir.join(format!("single-{stem}")).with_extension("raw")));
    }
}

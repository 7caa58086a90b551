//! The memory plan: its total is what an engine allocates (the allocator's
//! own report), `--plan` prints it and writes nothing, and a budget or a
//! device limit it exceeds is refused with the resource named.

use crate::common::*;
use vkem::engine::{Engine, EngineOptions, Resource};
use vkem::model::geometry::{ParallelBeam, Sampling};
use vkem::model::lattice::{Lattice, LatticeKind};

fn sampling(kind: LatticeKind) -> Sampling {
    let lattice = Lattice::centred(kind, [7, 6, 9], 0.2).unwrap();
    let geometry = ParallelBeam {
        angles: ParallelBeam::full_circle(12),
        nu: 11,
        nv: 10,
        pixel_size: [0.17, 0.19],
        center_offset: [0.0, 0.0],
    };
    Sampling::new(geometry, lattice, 0.05).unwrap()
}

/// The plan's total against the bytes the allocator holds for the engine
/// it plans (each allocation as large as its memory requirements, which
/// may round a resource up): equal up to that alignment.
#[test]
fn the_plan_is_what_the_engine_allocates() {
    let device = device();
    for kind in [LatticeKind::Cc, LatticeKind::Bcc] {
        for subsets in [1, 4] {
            let s = sampling(kind);
            let options = EngineOptions {
                subsets,
                figures_of_merit: true,
                ..Default::default()
            };
            let plan = Engine::plan(&device, &s, &options, None).unwrap();
            assert!(plan.fits());
            let volume = plan.resources[Resource::Volume as usize].extent;
            assert_eq!(
                volume,
                vkem::engine::resources::Extent::Image(s.lattice.dims)
            );
            let before = device.allocated_bytes();
            let engine = Engine::with_options(&device, s.clone(), options).unwrap();
            let held = device.allocated_bytes() - before;
            let planned = plan.total_bytes();
            // The allocator aligns each sub-allocation's start (at most
            // 256 bytes here), which it counts as the allocation's.
            let slack = 256 * plan.resources.len() as u64;
            assert!(
                planned <= held && held <= planned + slack,
                "{kind:?} S={subsets}: allocated {held}, planned {planned}"
            );
            drop(engine);
        }
    }
    assert_clean(&device);
}

/// `vkem reconstruct PROJ -o OUT WORDS`'s result.
fn reconstruct(
    proj: &std::path::Path,
    out: &std::path::Path,
    words: &[&str],
) -> std::process::Output {
    vkem_command()
        .arg("reconstruct")
        .arg(proj)
        .arg("-o")
        .arg(out)
        .args(words)
        .output()
        .unwrap()
}

/// `--plan` prints the table and the verdict and writes nothing; a budget
/// below the plan's total is refused before anything is allocated, naming
/// the budget and the largest resources, with the input's exit status.
#[test]
fn plan_prints_writes_nothing_and_a_small_budget_is_refused() {
    let dir = scratch("plan-cli");
    let proj = simulated_scan(&dir, &["--angles", "6", "--detector", "9,8"]);
    let out = dir.join("rec");
    let plan = reconstruct(&proj, &out, &["--lattice", "cc", "--plan", "--validate"]);
    check_run("--plan", &plan);
    let text = String::from_utf8_lossy(&plan.stdout);
    assert!(text.contains("# Memory plan"), "{text}");
    assert!(
        text.contains("| Measured | measured projections | image | 9 x 8 x 6 |"),
        "{text}"
    );
    assert!(text.contains("Fits: yes"), "{text}");
    assert!(std::fs::read_dir(&dir).unwrap().all(|e| {
        let name = e.unwrap().file_name().into_string().unwrap();
        !name.starts_with("rec")
    }));
    // The total it prints, as a budget, lets the run through; less does not.
    let total: u64 = text
        .split("bytes) on the device")
        .next()
        .and_then(|t| t.rsplit('(').next())
        .and_then(|t| t.trim().parse().ok())
        .unwrap_or_else(|| panic!("no total in {text}"));
    let run = |budget: u64| {
        let budget = budget.to_string();
        let words = [
            "--lattice",
            "cc",
            "--iterations",
            "1",
            "--overwrite",
            "--validate",
        ];
        reconstruct(
            &proj,
            &out,
            &[&words[..], &["--max-device-memory", &budget]].concat(),
        )
    };
    check_run("a budget of the plan's total", &run(total));
    // The run records the plan's total and the most it held, staging
    // buffers too (the largest, the projections' upload, comes on top of
    // the resources).
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("rec.json")).unwrap()).unwrap();
    let memory = &sidecar["vkem"]["device_memory"];
    assert_eq!(memory["planned_bytes"].as_u64(), Some(total), "{memory}");
    let peak = memory["peak_bytes"].as_u64().unwrap();
    assert!(peak > total && peak <= 2 * total, "{memory}");
    // Whole (--slabs 1), one byte less is refused; by default it is split
    // into slabs instead (tests/it/slabs.rs).
    let refused = reconstruct(
        &proj,
        &out,
        &[
            "--lattice",
            "cc",
            "--overwrite",
            "--slabs",
            "1",
            "--max-device-memory",
            &(total - 1).to_string(),
        ],
    );
    assert_eq!(refused.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("beyond --max-device-memory"), "{stderr}");
    assert!(stderr.contains("the largest resources: the "), "{stderr}");
    let bad = reconstruct(
        &proj,
        &out,
        &["--max-device-memory", "12 parsecs", "--overwrite"],
    );
    assert_eq!(bad.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(
        stderr.contains("--max-device-memory \"12 parsecs\""),
        "{stderr}"
    );
    // A plan reads the sidecar, not the data: with the data file emptied
    // it gives the same plan, where a run refuses the file.
    std::fs::write(proj.with_extension("raw"), b"").unwrap();
    let replan = reconstruct(&proj, &out, &["--lattice", "cc", "--plan"]);
    check_run("--plan without the data", &replan);
    assert!(
        String::from_utf8_lossy(&replan.stdout).contains(&format!("({total} bytes) on the device"))
    );
    let unread = run(total);
    assert_eq!(unread.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&unread.stderr).contains("scan.raw"));
}

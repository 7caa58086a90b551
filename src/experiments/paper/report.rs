//! The experiment's Markdown report: the tables of every run and the
//! verdict on each of the paper's claims, computed from the figures.

use super::outputs::{file_tag, settings};
use super::*;

fn verdict(ok: bool) -> &'static str {
    if ok {
        "supported"
    } else {
        "**not supported**"
    }
}

pub(super) fn write_report(
    setup: &Setup,
    runs: &[Run],
    noise_sets: &[(Option<f64>, Vec<f64>, f64)],
    spheres: Option<&str>,
) -> Result<PathBuf> {
    let (config, geometry, dt, judging) = (setup.config, &setup.geometry, setup.dt, setup.judging);
    let mut md = String::new();
    writeln!(md, "# vkem experiment: NN-MLEM on CC and BCC\n")?;
    let object = if judging.shepp_logan {
        "3D Shepp-Logan".to_string()
    } else {
        format!("`{}` ({})", config.object, setup.object.describe())
    };
    let region = if judging.shepp_logan {
        "the brain matter three CC spacings from every edge"
    } else {
        "the points within 0.6 of the centre where the object is at least a quarter of its \
         peak there, outside the hot region"
    };
    writeln!(
        md,
        "{object}, {} angles over 360 degrees on a {} x {} detector (pitch {:.5} x {:.5}), \
         step {:.5}, {} iterations from a constant 1. RMSE is over every lattice point \
         against the object point-sampled on the same lattice; the region variance is over \
         {region}. Noise: Poisson(n p)/n with n set for the target PSNR (seed {}).\n",
        geometry.angles.len(),
        geometry.nu,
        geometry.nv,
        geometry.pixel_size[0],
        geometry.pixel_size[1],
        dt,
        config.iterations,
        config.seed
    )?;
    writeln!(
        md,
        "Detector model: each datum simulated as the mean of {r} x {r} exact line integrals \
         over its pixel and modelled as the mean of {m} x {m} rays. Forward model: {f}.\n",
        r = config.data_rays,
        m = config.model_rays,
        f = match config.model {
            Model::Sampled => format!("the ray march with step {dt:.5} (the paper's)"),
            Model::Chord => "the exact chord of each ray through each Voronoi cell".to_string(),
        }
    )?;
    let mut table = Table::new(&[
        "setting",
        "realised PSNR",
        "lattice",
        "storage",
        "points",
        "RMSE final",
        "RMSE best",
        "region RMSE",
        "region variance",
        "s / iteration",
    ]);
    for r in runs {
        let realised = noise_sets
            .iter()
            .find(|(p, _, _)| noise_name(*p) == r.noise)
            .map_or(f64::NAN, |s| s.2);
        let secs = r.records.iter().map(|x| x.seconds).sum::<f64>() / r.records.len() as f64;
        table.row(&[
            r.setting.clone(),
            if realised.is_finite() {
                format!("{realised:.2} dB")
            } else {
                "-".into()
            },
            r.case.label.to_string(),
            format!("{:?}", r.lattice.dims),
            r.lattice.len().to_string(),
            format!("{:.5}", r.final_rmse()),
            format!("{:.5}", r.best_rmse()),
            format!("{:.5}", r.region_rmse()),
            format!("{:.3e}", r.variance()),
            format!("{secs:.3}"),
        ]);
    }
    md.push_str(&table.finish());
    writeln!(md, "\n## The paper's claims\n")?;
    let by = |setting: &str, tag: &str| {
        runs.iter()
            .find(|r| r.setting == setting && r.case.tag == tag)
    };
    // The claims are the paper's, of MLEM; MAP's settings are judged in
    // the tables below.
    let all = settings(runs);
    let mlem: Vec<String> = all
        .iter()
        .filter(|s| runs.iter().any(|r| &r.setting == *s && r.beta.is_none()))
        .cloned()
        .collect();
    let levels = if mlem.is_empty() { all.clone() } else { mlem };
    let mut equal_better = true;
    let mut fewer_ok = true;
    let mut lines = String::new();
    for l in &levels {
        let (Some(cc), Some(be), Some(bf)) = (by(l, "cc"), by(l, "bcc-equal"), by(l, "bcc-fewer"))
        else {
            continue;
        };
        equal_better &= be.final_rmse() < cc.final_rmse();
        fewer_ok &= bf.final_rmse() <= cc.final_rmse();
        writeln!(
            lines,
            "- {l}: region RMSE CC {:.5}, BCC equal {:.5}, BCC -29% {:.5}",
            cc.region_rmse(),
            be.region_rmse(),
            bf.region_rmse()
        )?;
        writeln!(
            lines,
            "- {l}: final RMSE CC {:.5}, BCC equal {:.5} ({:+.1}%), BCC -29% {:.5} ({:+.1}%)",
            cc.final_rmse(),
            be.final_rmse(),
            100.0 * (be.final_rmse() / cc.final_rmse() - 1.0),
            bf.final_rmse(),
            100.0 * (bf.final_rmse() / cc.final_rmse() - 1.0)
        )?;
    }
    writeln!(
        md,
        "1. *BCC is more accurate than CC at every noise level*: {}.",
        verdict(equal_better)
    )?;
    writeln!(
        md,
        "2. *BCC with 29% fewer samples is still at least as accurate as CC*: {}.\n",
        verdict(fewer_ok)
    )?;
    md.push_str(&lines);
    let mut ratios = Vec::new();
    for l in levels.iter().filter(|l| !l.starts_with("noiseless")) {
        if let (Some(cc), Some(be)) = (by(l, "cc"), by(l, "bcc-equal")) {
            ratios.push((l.clone(), be.variance() / cc.variance()));
        }
    }
    let lower = !ratios.is_empty() && ratios.iter().all(|(_, r)| *r < 1.0);
    writeln!(
        md,
        "\n3. *Lower noise variance on BCC (the paper saw about half)*: {}.\n",
        verdict(lower)
    )?;
    for (l, r) in &ratios {
        writeln!(md, "- {l}: variance BCC equal / CC = {r:.3}")?;
    }
    md.push_str(&metric_claims(runs, &all)?);
    md.push_str(&map_claims(runs)?);
    writeln!(
        md,
        "\nThese verdicts are what this run measured, at this size; nothing was tuned to agree. \
         With a detector of N rows for N CC slices, each detector row meets the interleaved BCC \
         slices (a/2 apart) at varying heights, so some BCC cells are cut only near their tips; \
         `--detector-rows` samples z more finely.\n"
    )?;
    writeln!(md, "## Pictures\n")?;
    writeln!(md, "RMSE per iteration (Figure 6): ")?;
    for l in &all {
        write!(md, "![{l}](rmse-{}.png) ", file_tag(l))?;
    }
    writeln!(
        md,
        "\n\nSlices at z = {SLICE_Z} (window {:.2} to {:.2}), each lattice shown through its own \
         nearest-neighbour function on the CC display grid (same physical size); BCC also as its \
         stored even slice, one texel per pixel (`*-native.png`, same pixel size):\n",
        judging.window.0, judging.window.1
    )?;
    for r in runs {
        let base = format!("{}-{}", r.case.tag, file_tag(&r.setting));
        write!(md, "![{} {}](slice-{base}.png) ", r.case.label, r.setting)?;
    }
    writeln!(
        md,
        "\n\nTruths: ![CC](slice-truth-cc.png) ![BCC](slice-truth-bcc-equal.png)\n"
    )?;
    writeln!(
        md,
        "Profiles at y = {}, z = {SLICE_Z} (Figure 8, bottom row): ",
        judging.profile_y
    )?;
    for l in &all {
        write!(md, "![{l}](profile-{}.png) ", file_tag(l))?;
    }
    if let Some(s) = spheres {
        writeln!(md, "\n\n## Small spheres\n\n{s}")?;
    }
    writeln!(
        md,
        "\nAll numbers per iteration are in `rmse.csv`; the function-space errors in \
         `function_space.csv`, the contrast recovery and noise per iteration in \
         `contrast_noise.csv` (plots `contrast-noise-*.png`)."
    )?;
    let path = config.out.join("report.md");
    crate::io::write_atomic(&path, md.as_bytes())?;
    Ok(path)
}

/// The background noise of a run's curve where it last passes contrast
/// recovery `c`, by linear interpolation between its iterates (early
/// MLEM iterates overshoot the contrast of a small region while they are
/// still blurred, so the last passage is the one at the resolution the
/// run ends at); `None` where it does not reach `c`.
fn noise_at_contrast(curve: &[ContrastNoise], c: f64) -> Option<f64> {
    if let Some(last) = curve.last().filter(|l| l.contrast_recovery == c) {
        return Some(last.background_relative_sd);
    }
    curve.windows(2).rev().find_map(|w| {
        let (a, b) = (w[0], w[1]);
        let (lo, hi) = (
            a.contrast_recovery.min(b.contrast_recovery),
            a.contrast_recovery.max(b.contrast_recovery),
        );
        (lo <= c && c <= hi && hi > lo).then(|| {
            let t = (c - a.contrast_recovery) / (b.contrast_recovery - a.contrast_recovery);
            a.background_relative_sd + t * (b.background_relative_sd - a.background_relative_sd)
        })
    })
}

/// The table of which claim each metric supports: per noise level, BCC
/// (equal density, and 29% fewer) against CC by whole-volume RMSE,
/// function-space RMSE, smoothed function-space RMSE and background noise
/// at equal contrast recovery; computed, never written by hand.
fn metric_claims(runs: &[Run], levels: &[String]) -> Result<String> {
    let mut md = String::new();
    writeln!(md, "\n### Each metric's verdict\n")?;
    writeln!(
        md,
        "The function-space RMSE judges each reconstruction as the function it stands for \
         (each point's value over its Voronoi cell) against the continuous object on one grid \
         of [-1, 1]^3 for every lattice (± its last refinement's change); the smoothed one \
         after both are convolved with a Gaussian of the CC spacing. Noise at equal contrast: \
         the background's relative SD where each curve of contrast recovery (Shepp-Logan: \
         ellipsoid 5, +2% over the brain, shrunk to 70%; blobs: the hottest blob's ball of one \
         sigma) against background noise (the region of the variance) last passes the lowest \
         final contrast recovery of the three (early iterates overshoot a small region's \
         contrast while still blurred). Where the background is not flat (every object but \
         Shepp-Logan) the noise is the SD of the difference from the same lattice's \
         reconstruction of the noiseless data at the same iteration and beta, so it needs the \
         noiseless set.\n"
    )?;
    let mut table = Table::new(&[
        "setting",
        "lattice",
        "RMSE (points)",
        "function RMSE",
        "smoothed RMSE",
        "final CRC",
        "noise at equal CRC",
    ]);
    let mut verdicts = Table::new(&[
        "setting",
        "metric",
        "BCC equal better than CC",
        "BCC -29% at least as good as CC",
    ]);
    for l in levels {
        let of = |tag: &str| runs.iter().find(|r| &r.setting == l && r.case.tag == tag);
        let (Some(cc), Some(be), Some(bf)) = (of("cc"), of("bcc-equal"), of("bcc-fewer")) else {
            continue;
        };
        // The lowest final contrast recovery of the three: each curve
        // passes it on its way there.
        let reach = |r: &Run| r.contrast.last().map_or(f64::NAN, |c| c.contrast_recovery);
        let common = reach(cc).min(reach(be)).min(reach(bf));
        let noise =
            |r: &Run| noise_at_contrast(&r.contrast, common).filter(|v: &f64| v.is_finite());
        for r in [cc, be, bf] {
            let last = r.contrast.last();
            table.row(&[
                l.clone(),
                r.case.label.to_string(),
                format!("{:.5}", r.final_rmse()),
                format!(
                    "{:.5} ± {:.1}%",
                    r.function.0.value,
                    100.0 * r.function.0.change
                ),
                format!(
                    "{:.5} ± {:.1}%",
                    r.function.1.value,
                    100.0 * r.function.1.change
                ),
                last.map_or("-".into(), |c| format!("{:.3}", c.contrast_recovery)),
                noise(r).map_or("-".into(), |v| format!("{v:.4} at CRC {common:.3}")),
            ]);
        }
        for (metric, value) in [
            (
                "RMSE (points)",
                &(|r: &Run| Some(r.final_rmse())) as &dyn Fn(&Run) -> Option<f64>,
            ),
            ("function RMSE", &|r: &Run| Some(r.function.0.value)),
            ("smoothed RMSE", &|r: &Run| Some(r.function.1.value)),
            ("noise at equal CRC", &|r: &Run| noise(r)),
        ] {
            verdicts.row(&[
                l.clone(),
                metric.to_string(),
                yes_no(beats(value(be), value(cc), true)).to_string(),
                yes_no(beats(value(bf), value(cc), false)).to_string(),
            ]);
        }
    }
    md.push_str(&table.finish());
    md.push('\n');
    md.push_str(&verdicts.finish());
    Ok(md)
}

/// Whether figure `a` beats `b` (lower; `strict`: `<`, else `<=`);
/// `None` where either is missing or not finite.
fn beats(a: Option<f64>, b: Option<f64>, strict: bool) -> Option<bool> {
    match (a, b) {
        (Some(a), Some(b)) if a.is_finite() && b.is_finite() => {
            Some(if strict { a < b } else { a <= b })
        }
        _ => None,
    }
}

/// A verdict's cell.
fn yes_no(verdict: Option<bool>) -> &'static str {
    match verdict {
        Some(true) => "yes",
        Some(false) => "no",
        None => "-",
    }
}

/// Whether a run's objective fell from its best iterate to its last (by
/// more than 1e-7 of it): one-step-late past its reach.
fn objective_fell(r: &Run) -> bool {
    let objectives: Vec<f64> = r
        .records
        .iter()
        .map(|x| x.objective)
        .filter(|v| v.is_finite())
        .collect();
    let best = objectives.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    objectives
        .last()
        .is_some_and(|&last| last < best - 1e-7 * best.abs())
}

/// A MAP run that is not a MAP estimate: its objective fell. (OSL's guard
/// holding a few points, where the estimate is near 0, is not enough:
/// the rest of the volume still climbs the objective.)
fn past_reach(r: &Run) -> bool {
    objective_fell(r)
}

/// The contrast recoveries at which MAP's sweeps compare noise.
const MATCHED_CRC: [f64; 3] = [0.5, 0.7, 0.9];

/// MAP's verdicts: per noise level and lattice, the final contrast
/// recovery, noise and RMSE at each beta, and BCC against CC at matched
/// contrast recovery along the beta sweep (noise against resolution: a
/// larger beta smooths more, recovering less contrast with less noise)
/// and at each lattice's best beta.
fn map_claims(runs: &[Run]) -> Result<String> {
    let mut md = String::new();
    let mut levels: Vec<&str> = Vec::new();
    for r in runs.iter().filter(|r| r.beta.is_some()) {
        if !levels.contains(&r.noise.as_str()) {
            levels.push(&r.noise);
        }
    }
    if levels.is_empty() {
        return Ok(md);
    }
    writeln!(md, "\n### MAP along the beta sweep\n")?;
    writeln!(
        md,
        "Each beta is its own reconstruction, judged at its final iterate. A noisy run's \
         resolution is its estimator's, measured without the realisation's noise: the contrast \
         recovery (CRC) of the same lattice's reconstruction of the noiseless data at the same \
         beta, where the noiseless set ran (else the noisy run's own). Noise at matched CRC: \
         each lattice's noise interpolated along its sweep (beta falling, contrast rising) at \
         CRC 0.5, 0.7 and 0.9 where all three lattices' sweeps reach them (else at the \
         highest CRC they share). Guarded points: those whose \
         one-step-late denominator was not positive in the last iteration (kept at their \
         value), and whether the objective fell from its best iterate to the last: OSL's \
         known breakdown at a large beta, where a run is no longer a MAP estimate; runs whose \
         objective fell (or whose noiseless twin's did) are left out of the matched-CRC curves \
         and the best beta.\n"
    )?;
    let mut table = Table::new(&[
        "noise",
        "lattice",
        "beta",
        "CRC",
        "noise",
        "RMSE (points)",
        "smoothed RMSE",
        "guarded points",
        "objective fell",
    ]);
    let mut verdicts = Table::new(&[
        "noise",
        "figure",
        "CC",
        "BCC equal",
        "BCC -29%",
        "BCC equal better than CC",
        "BCC -29% at least as good as CC",
    ]);
    for level in levels {
        // Each lattice's sweep, beta falling.
        let sweep = |tag: &str| -> Vec<&Run> {
            let mut v: Vec<&Run> = runs
                .iter()
                .filter(|r| r.noise == level && r.case.tag == tag && r.beta.is_some())
                .collect();
            v.sort_by(|a, b| b.beta.unwrap_or(0.0).total_cmp(&a.beta.unwrap_or(0.0)));
            v
        };
        let sweeps: Vec<Vec<&Run>> = CASES.iter().map(|c| sweep(c.tag)).collect();
        // Each run's point: the noiseless twin's CRC, its own noise.
        let twin = |r: &Run| {
            runs.iter()
                .find(|t| t.noise == "noiseless" && t.case.tag == r.case.tag && t.beta == r.beta)
        };
        let twin_crc = |r: &Run| -> Option<f64> {
            twin(r)
                .and_then(|t| t.contrast.last())
                .map(|c| c.contrast_recovery)
        };
        for s in &sweeps {
            for r in s {
                let last = r.contrast.last();
                let crc = twin_crc(r).or(last.map(|c| c.contrast_recovery));
                table.row(&[
                    level.to_string(),
                    r.case.label.to_string(),
                    format!("{}", r.beta.unwrap_or(0.0)),
                    crc.map_or("-".into(), |c| format!("{c:.3}")),
                    last.filter(|c| c.background_relative_sd.is_finite())
                        .map_or("-".into(), |c| format!("{:.4}", c.background_relative_sd)),
                    format!("{:.5}", r.final_rmse()),
                    format!("{:.5}", r.function.1.value),
                    r.records.last().map_or(0, |x| x.prior_guarded).to_string(),
                    if objective_fell(r) { "yes" } else { "no" }.to_string(),
                ]);
            }
        }
        // The curves and the best beta from the runs that are MAP
        // estimates: neither the run nor its noiseless twin past
        // one-step-late's reach.
        let sweeps: Vec<Vec<&Run>> = sweeps
            .into_iter()
            .map(|s| {
                s.into_iter()
                    .filter(|r| !past_reach(r) && !twin(r).is_some_and(past_reach))
                    .collect()
            })
            .collect();
        let curve = |s: &[&Run]| -> Vec<ContrastNoise> {
            s.iter()
                .filter_map(|r| {
                    r.contrast.last().map(|c| ContrastNoise {
                        contrast_recovery: twin_crc(r).unwrap_or(c.contrast_recovery),
                        ..*c
                    })
                })
                .collect()
        };
        let span = |s: &[&Run]| {
            curve(s)
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
                    (lo.min(c.contrast_recovery), hi.max(c.contrast_recovery))
                })
        };
        let (low, high) = sweeps
            .iter()
            .map(|s| span(s))
            .fold((f64::NEG_INFINITY, f64::INFINITY), |(lo, hi), (l, h)| {
                (lo.max(l), hi.min(h))
            });
        let matched = |crc: f64| -> Vec<Option<f64>> {
            sweeps
                .iter()
                .map(|s| noise_at_contrast(&curve(s), crc).filter(|v| v.is_finite()))
                .collect()
        };
        let best = |f: &dyn Fn(&Run) -> f64| -> Vec<Option<f64>> {
            sweeps
                .iter()
                .map(|s| {
                    s.iter()
                        .map(|r| f(r))
                        .filter(|v| v.is_finite())
                        .reduce(f64::min)
                })
                .collect()
        };
        let mut rows: Vec<(String, Vec<Option<f64>>)> = Vec::new();
        let measured = sweeps.iter().flatten().any(|r| !r.contrast.is_empty());
        if level == "noiseless" || !measured {
            // No noise to compare, or no hot region to match.
        } else if low <= high {
            // Fixed levels, comparable across objects, where all three
            // sweeps reach them; else the highest CRC they share.
            let levels: Vec<f64> = MATCHED_CRC
                .iter()
                .copied()
                .filter(|c| (low..=high).contains(c))
                .collect();
            for crc in if levels.is_empty() {
                vec![high]
            } else {
                levels
            } {
                rows.push((format!("noise at CRC {crc:.3}"), matched(crc)));
            }
        } else {
            rows.push((
                "noise at matched CRC (no CRC common to all)".into(),
                vec![None; 3],
            ));
        }
        rows.extend([
            (
                "best RMSE (points) over beta".into(),
                best(&|r| r.final_rmse()),
            ),
            (
                "best smoothed RMSE over beta".into(),
                best(&|r| r.function.1.value),
            ),
        ]);
        for (figure, v) in rows {
            let show = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.5}"));
            verdicts.row(&[
                level.to_string(),
                figure,
                show(v[0]),
                show(v[1]),
                show(v[2]),
                yes_no(beats(v[1], v[0], true)).into(),
                yes_no(beats(v[2], v[0], false)).into(),
            ]);
        }
    }
    md.push_str(&table.finish());
    md.push('\n');
    md.push_str(&verdicts.finish());
    Ok(md)
}

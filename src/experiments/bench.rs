//! `vkem bench`: run time against error for every projector pair. For each
//! lattice, forward kernel, back-projector (matched or voxel-driven), step
//! and noise level, and for nearest neighbour also the chord model (no
//! step), it reconstructs simulated Shepp-Logan data and records
//! seconds per iteration, total seconds, RMSE after the last iteration and
//! the best RMSE reached, the pair's dot-product mismatch, and whether the
//! log-likelihood ever fell.

use crate::engine::{Engine, EngineOptions, MlemSettings};
use crate::mlem::PhaseSeconds;
use crate::model::chord::Model;
use crate::model::geometry::{ParallelBeam, Sampling};
use crate::model::kernel::{BackProjector, Kernel};
use crate::model::lattice::{Lattice, LatticeKind};
use crate::model::phantom::Phantom;
use crate::report::markdown::Table;
use crate::report::plot::{self, Series, PALETTE};
use crate::vk::Device;
use anyhow::{ensure, Result};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    /// CC lattice N^3 and N x N detector; BCC at equal density.
    pub size: u32,
    pub angles: u32,
    pub iterations: u32,
    /// Steps as fractions of the pixel pitch.
    pub steps: Vec<f64>,
    /// Target PSNRs; `None` is noiseless.
    pub noise: Vec<Option<f64>>,
    pub lattices: Vec<LatticeKind>,
    /// Forward models: the sampled one runs every kernel at every step, the
    /// chord model nearest neighbour once (it has no step).
    pub models: Vec<Model>,
    /// Kernels to run, by name (each lattice runs those it has); empty:
    /// every kernel.
    pub kernels: Vec<String>,
    pub seed: u64,
    pub out: PathBuf,
}

/// One measured configuration.
#[derive(Clone, Debug)]
pub struct BenchRow {
    pub lattice: LatticeKind,
    pub kernel: Kernel,
    pub back: BackProjector,
    pub model: Model,
    /// The step as a fraction of the pitch (NaN for the chord model).
    pub step: f64,
    pub noise: Option<f64>,
    pub seconds_per_iteration: f64,
    /// Mean device seconds per iteration of each phase (forward,
    /// correction, gather, update, metrics), when the queue has timestamps.
    pub phase_seconds: Option<PhaseSeconds>,
    pub total_seconds: f64,
    pub final_rmse: f64,
    pub best_rmse: f64,
    /// |<Ax, y> - <x, B^T y>| / <Ax, y> for random positive x, y.
    pub mismatch: f64,
    pub likelihood_fell: bool,
}

/// Runs every configuration; writes `bench.csv`, `bench.md`, `bench.png`
/// and `figure5.png` into `config.out` and returns the rows.
pub fn run(
    device: &Arc<Device>,
    config: &BenchConfig,
    mut progress: impl FnMut(&str),
) -> Result<Vec<BenchRow>> {
    ensure!(config.size >= 8, "bench size {} is below 8", config.size);
    ensure!(
        !config.steps.is_empty() && config.steps.iter().all(|s| *s > 0.0 && s.is_finite()),
        "steps must be positive fractions of the pitch, got {:?}",
        config.steps
    );
    for name in &config.kernels {
        ensure!(
            config
                .lattices
                .iter()
                .any(|&l| Kernel::parse(name, l).is_ok()),
            "kernel {name:?} exists on none of the lattices {:?}",
            config.lattices.iter().map(|l| l.name()).collect::<Vec<_>>()
        );
    }
    std::fs::create_dir_all(&config.out)?;
    let geometry = ParallelBeam::unit_square(config.angles, config.size);
    let pitch = geometry.pixel_size[0];
    geometry.validate()?;
    let phantom = Phantom::shepp_logan();
    let clean = phantom.project(&geometry);
    let mut rows = Vec::new();
    for &noise in &config.noise {
        let data: Vec<f32> = match noise {
            None => clean.iter().map(|&v| v as f32).collect(),
            Some(db) => crate::model::simulate::noise_for_psnr(&clean, db, config.seed)?
                .1
                .iter()
                .map(|&v| v as f32)
                .collect(),
        };
        for &kind in &config.lattices {
            let lattice = Lattice::for_box(kind, 2.0, 2.0, kind.comparable_spacing(pitch, false))?;
            let truth: Vec<f32> = phantom.sample(&lattice).iter().map(|&v| v as f32).collect();
            let chosen = |k: &Kernel| {
                config.kernels.is_empty()
                    || config
                        .kernels
                        .iter()
                        .any(|n| Kernel::parse(n, kind).ok() == Some(*k))
            };
            for &kernel in Kernel::available(kind).iter().filter(|k| chosen(k)) {
                for back in [BackProjector::Matched, BackProjector::VoxelDriven] {
                    // (model, step): every step of the sampled model, and
                    // the chord model once for nearest neighbour.
                    let mut runs: Vec<(Model, f64)> = Vec::new();
                    for &model in &config.models {
                        match model {
                            Model::Sampled => runs.extend(config.steps.iter().map(|&s| (model, s))),
                            Model::Chord if kernel == Kernel::Nearest => {
                                runs.push((model, f64::NAN))
                            }
                            Model::Chord => {}
                        }
                    }
                    for (model, step) in runs {
                        // The chord model's step only bounds the sample grid
                        // nothing of it uses.
                        let dt = if step.is_nan() { 0.5 } else { step } * pitch;
                        let sampling =
                            Sampling::with_kernel(geometry.clone(), lattice.clone(), dt, kernel)?
                                .with_model(model)?;
                        let label = format!(
                            "{} {} / {} {} {}",
                            kind.name(),
                            kernel.name(),
                            back.name(),
                            step_label(model, step),
                            noise.map_or("noiseless".into(), |d| format!("{d} dB"))
                        );
                        progress(&label);
                        rows.push(measure(
                            device,
                            config,
                            sampling,
                            &data,
                            &truth,
                            (kind, kernel, back, model, step, noise),
                        )?);
                    }
                }
            }
        }
    }
    write_outputs(config, &rows)?;
    Ok(rows)
}

type Key = (LatticeKind, Kernel, BackProjector, Model, f64, Option<f64>);

/// `step 0.5` for the sampled model, `chord` for the chord model.
pub fn step_label(model: Model, step: f64) -> String {
    match model {
        Model::Sampled => format!("step {step}"),
        Model::Chord => "chord".to_string(),
    }
}

fn measure(
    device: &Arc<Device>,
    config: &BenchConfig,
    sampling: Sampling,
    data: &[f32],
    truth: &[f32],
    key: Key,
) -> Result<BenchRow> {
    let (lattice, kernel, back, model, step, noise) = key;
    let options = EngineOptions {
        back_projector: back,
        figures_of_merit: true,
        ..Default::default()
    };
    let mut engine = Engine::with_options(device, sampling.clone(), options)?;
    // The pair's mismatch on random positive vectors.
    let x = crate::model::simulate::uniform_values(sampling.lattice.len(), 0.1, 1.0, config.seed);
    let y =
        crate::model::simulate::uniform_values(sampling.geometry.len(), 0.1, 1.0, config.seed + 1);
    let ax = engine.forward(&x)?;
    let bty = engine.back(&y)?;
    let dot = |a: &[f32], b: &[f32]| {
        a.iter()
            .zip(b)
            .map(|(p, q)| f64::from(*p) * f64::from(*q))
            .sum::<f64>()
    };
    let (lhs, rhs) = (dot(&ax, &y), dot(&x, &bty));
    let mismatch = (lhs - rhs).abs() / lhs.abs();

    engine.set_truth(truth, None)?;
    let settings = MlemSettings {
        iterations: config.iterations,
        ..Default::default()
    };
    let result = engine.reconstruct(data, &settings, |_, _| {})?;
    let scale: f64 = data.iter().map(|&v| f64::from(v)).sum::<f64>().max(1.0);
    let mut previous = result.initial_log_likelihood;
    let mut likelihood_fell = false;
    for r in &result.records {
        likelihood_fell |= r.log_likelihood < previous - 1e-6 * scale;
        previous = r.log_likelihood;
    }
    let rmse: Vec<f64> = result
        .records
        .iter()
        .map(|r| r.figures.map_or(f64::NAN, |f| f.rmse))
        .collect();
    let total: f64 = result.records.iter().map(|r| r.seconds).sum();
    let n = f64::from(config.iterations);
    let phase_seconds = PhaseSeconds::total(&result.records)
        .map(|t| PhaseSeconds::from_array(t.to_array().map(|s| s / n)));
    Ok(BenchRow {
        lattice,
        kernel,
        back,
        model,
        step,
        noise,
        seconds_per_iteration: total / f64::from(config.iterations),
        phase_seconds,
        total_seconds: total,
        final_rmse: *rmse.last().unwrap_or(&f64::NAN),
        best_rmse: rmse.iter().copied().fold(f64::INFINITY, f64::min),
        mismatch,
        likelihood_fell,
    })
}

/// Indices of the rows on the Pareto front of (total seconds, final RMSE):
/// no other row is both faster and more accurate.
pub fn pareto_front(rows: &[BenchRow]) -> Vec<usize> {
    (0..rows.len())
        .filter(|&i| {
            !rows.iter().enumerate().any(|(j, o)| {
                j != i
                    && o.total_seconds <= rows[i].total_seconds
                    && o.final_rmse <= rows[i].final_rmse
                    && (o.total_seconds < rows[i].total_seconds
                        || o.final_rmse < rows[i].final_rmse)
            })
        })
        .collect()
}

fn write_outputs(config: &BenchConfig, rows: &[BenchRow]) -> Result<()> {
    let noise = |n: Option<f64>| n.map_or("noiseless".to_string(), |d| format!("PSNR {d}"));
    let mut csv = String::from("lattice,kernel,back,model,step,noise,seconds_per_iteration,total_seconds,final_rmse,best_rmse,mismatch,likelihood_fell,forward_seconds,correction_seconds,gather_seconds,update_seconds,metrics_seconds\n");
    // Per iteration, of the phases; empty without timestamps.
    let phases = |r: &BenchRow| match r.phase_seconds {
        Some(p) => p.to_array().map(|s| format!("{s:.6}")).join(","),
        None => ",,,,".to_string(),
    };
    for r in rows {
        writeln!(
            csv,
            "{},{},{},{},{},{},{:.6},{:.6},{:.8e},{:.8e},{:.3e},{},{}",
            r.lattice.name(),
            r.kernel.name(),
            r.back.name(),
            r.model.name(),
            if r.step.is_nan() {
                String::new()
            } else {
                r.step.to_string()
            },
            noise(r.noise),
            r.seconds_per_iteration,
            r.total_seconds,
            r.final_rmse,
            r.best_rmse,
            r.mismatch,
            r.likelihood_fell,
            phases(r)
        )?;
    }
    crate::io::write_atomic(&config.out.join("bench.csv"), csv.as_bytes())?;
    let mut md = format!(
        "# vkem bench\n\nShepp-Logan, CC {}^3 (BCC at equal density), {} angles of {} x {}, {} iterations. \
         Step is a fraction of the pixel pitch (the chord model has none); mismatch is |<Ax,y> - <x,B^T y>| / <Ax,y> on random \
         positive vectors; a Pareto row is one no other row beats in both total seconds and final RMSE \
         (within its noise level).\n\n",
        config.size, config.angles, config.size, config.size, config.iterations
    );
    let mut table = Table::new(&[
        "noise",
        "lattice",
        "kernel",
        "back",
        "model",
        "s/iter",
        "forward / correction / gather / update s",
        "total s",
        "RMSE final",
        "RMSE best",
        "mismatch",
        "LL fell",
        "Pareto",
    ]);
    let mut series = Vec::new();
    for (n_level, level) in config.noise.iter().enumerate() {
        let idx: Vec<usize> = (0..rows.len())
            .filter(|&i| rows[i].noise == *level)
            .collect();
        let subset: Vec<BenchRow> = idx.iter().map(|&i| rows[i].clone()).collect();
        let front = pareto_front(&subset);
        for (k, r) in subset.iter().enumerate() {
            table.row(&[
                noise(r.noise),
                r.lattice.name().to_string(),
                r.kernel.name().to_string(),
                r.back.name().to_string(),
                step_label(r.model, r.step),
                format!("{:.4}", r.seconds_per_iteration),
                r.phase_seconds.map_or("-".to_string(), |p| {
                    format!(
                        "{:.4} / {:.4} / {:.4} / {:.4}",
                        p.forward, p.correction, p.gather, p.update
                    )
                }),
                format!("{:.3}", r.total_seconds),
                format!("{:.5}", r.final_rmse),
                format!("{:.5}", r.best_rmse),
                format!("{:.2e}", r.mismatch),
                (if r.likelihood_fell { "**yes**" } else { "no" }).to_string(),
                (if front.contains(&k) { "*" } else { "" }).to_string(),
            ]);
        }
        // One marker series per pair for this level, and the front as a line.
        for (k, r) in subset.iter().enumerate() {
            series.push(Series {
                label: String::new(),
                points: vec![(r.total_seconds, r.final_rmse)],
                colour: PALETTE[k % PALETTE.len()],
                markers: true,
            });
        }
        let mut f: Vec<(f64, f64)> = front
            .iter()
            .map(|&k| (subset[k].total_seconds, subset[k].final_rmse))
            .collect();
        f.sort_by(|a, b| a.0.total_cmp(&b.0));
        series.push(Series {
            label: format!("Pareto front, {}", noise(*level)),
            points: f,
            colour: [[0, 0, 0], [150, 150, 150], [90, 60, 30]][n_level % 3],
            markers: false,
        });
    }
    md.push_str(&table.finish());
    md.push_str("\n![run time against RMSE](bench.png)\n");
    // The paper's Figure 5: RMSE after the last iteration by lattice and
    // kernel (matched pairs, the first step), grouped by noise level.
    let groups: Vec<(String, Vec<(String, f64)>)> = config
        .noise
        .iter()
        .map(|level| {
            let bars = rows
                .iter()
                .filter(|r| {
                    r.noise == *level
                        && r.back == BackProjector::Matched
                        && r.model == Model::Sampled
                        && r.step == config.steps[0]
                })
                .map(|r| {
                    (
                        format!("{} {}", r.lattice.name(), r.kernel.name()),
                        r.final_rmse,
                    )
                })
                .collect();
            (noise(*level), bars)
        })
        .collect();
    plot::write_bar_chart(
        &config.out.join("figure5.png"),
        &format!(
            "RMSE after {} iterations, matched pairs (the paper's Figure 5)",
            config.iterations
        ),
        "RMSE",
        &groups,
    )?;
    md.push_str("\n![RMSE by lattice, kernel and noise level](figure5.png)\n");
    crate::io::write_atomic(&config.out.join("bench.md"), md.as_bytes())?;
    // Only the fronts carry legend labels: the markers are listed in bench.md.
    plot::write_plot(
        &config.out.join("bench.png"),
        "final RMSE against total seconds (markers: configurations; lines: Pareto fronts)",
        "total seconds",
        "RMSE",
        &series,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t: f64, e: f64) -> BenchRow {
        BenchRow {
            lattice: LatticeKind::Cc,
            kernel: Kernel::Nearest,
            back: BackProjector::Matched,
            model: Model::Sampled,
            step: 0.5,
            noise: None,
            seconds_per_iteration: t,
            phase_seconds: None,
            total_seconds: t,
            final_rmse: e,
            best_rmse: e,
            mismatch: 0.0,
            likelihood_fell: false,
        }
    }

    #[test]
    fn pareto_front_keeps_only_the_undominated() {
        let rows = [
            row(1.0, 0.5),
            row(2.0, 0.3),
            row(3.0, 0.4),
            row(0.5, 0.9),
            row(2.0, 0.3),
        ];
        // (3, 0.4) is beaten by (2, 0.3); the two equal rows both stay.
        assert_eq!(pareto_front(&rows), vec![0, 1, 3, 4]);
    }
}

//! The SPECT scene of `vkem demo --spect` (issue 21): activity in a water
//! cylinder with a hot sphere, a cold dense rod and a light "lung" insert,
//! its attenuated projections with a scatter-like background and Poisson
//! noise, reconstructed by MLEM without correction, with the attenuation
//! inside the pair, and with the background too. The report shows the
//! cupping of the uncorrected image and its correction: the central slices,
//! a profile, and a table of errors against the truth.
//!
//! The data are the matched model's, n (A_mu l) + b of the truth sampled on
//! the reconstruction's lattice (the inverse crime: the corrections are
//! shown at their best, the staircase of the phantom's edges aside).

use crate::engine::{Engine, EngineOptions, MlemSettings};
use crate::model::geometry::{ParallelBeam, Sampling};
use crate::model::lattice::{Lattice, LatticeKind};
use crate::report::markdown::Table;
use crate::report::picture::{axial_slice, write_grey_png};
use crate::report::plot::{write_plot, Series, PALETTE};
use crate::vk::Device;
use anyhow::Result;
use std::path::PathBuf;
use std::sync::Arc;

/// The scene's size and acquisition.
#[derive(Clone, Debug)]
pub struct SpectConfig {
    /// Lattice points (and detector pixels) across the box [-1, 1].
    pub size: u32,
    pub angles: u32,
    pub iterations: u32,
    /// Poisson count scale: datum = Poisson(counts ybar) / counts.
    pub counts: f64,
    /// The background's level as a fraction of the mean attenuated datum.
    pub background_fraction: f64,
    pub seed: u64,
    pub out: PathBuf,
}

impl SpectConfig {
    /// The demo's scene: 40^3, 60 angles, 20 iterations (a minute on
    /// lavapipe), 20% background.
    pub fn demo(out: PathBuf) -> Self {
        SpectConfig {
            size: 40,
            angles: 60,
            iterations: 20,
            counts: 200.0,
            background_fraction: 0.2,
            seed: 1,
            out,
        }
    }
}

/// One reconstruction's figures against the truth.
#[derive(Clone, Debug)]
pub struct Figures {
    pub name: &'static str,
    /// RMSE inside the cylinder (r <= 0.75), relative to the truth's mean there.
    pub relative_rmse: f64,
    /// Mean of the uniform water near the centre over its mean near the
    /// rim (1 for the truth; below 1: cupping).
    pub centre_to_rim: f64,
    /// Mean of the hot sphere over its true value.
    pub hot_recovery: f64,
}

const WATER_RADIUS: f64 = 0.8;
const WATER_MU: f32 = 1.5;
/// A rod along z: its centre in the plane, radius, and mu.
struct Rod {
    centre: [f64; 2],
    radius: f64,
    mu: f32,
}
/// Cold and dense (bone-like).
const DENSE: Rod = Rod {
    centre: [-0.4, 0.25],
    radius: 0.12,
    mu: 3.0,
};
/// Light (lung-like), with activity 0.3.
const LIGHT: Rod = Rod {
    centre: [0.3, -0.35],
    radius: 0.2,
    mu: 0.5,
};
const LIGHT_ACTIVITY: f32 = 0.3;
/// The hot sphere: centre, radius, activity.
const HOT_CENTRE: [f64; 3] = [0.3, 0.3, 0.0];
const HOT_RADIUS: f64 = 0.16;
const HOT_ACTIVITY: f32 = 4.0;

impl Rod {
    fn holds(&self, x: &[f64; 3]) -> bool {
        (x[0] - self.centre[0]).hypot(x[1] - self.centre[1]) <= self.radius
    }
}

fn in_hot_sphere(x: &[f64; 3]) -> bool {
    let d: f64 = (0..3).map(|c| (x[c] - HOT_CENTRE[c]).powi(2)).sum();
    d <= HOT_RADIUS * HOT_RADIUS
}

/// The activity and mu at a point.
fn scene(x: &[f64; 3]) -> (f32, f32) {
    if x[0].hypot(x[1]) > WATER_RADIUS {
        (0.0, 0.0)
    } else if DENSE.holds(x) {
        (0.0, DENSE.mu)
    } else if LIGHT.holds(x) {
        (LIGHT_ACTIVITY, LIGHT.mu)
    } else if in_hot_sphere(x) {
        (HOT_ACTIVITY, WATER_MU)
    } else {
        (1.0, WATER_MU)
    }
}

/// Runs the scene: data, three reconstructions, pictures and the report.
pub fn run(device: &Arc<Device>, config: &SpectConfig) -> Result<Vec<Figures>> {
    std::fs::create_dir_all(&config.out)?;
    let pitch = 2.0 / f64::from(config.size);
    let geometry = ParallelBeam {
        angles: ParallelBeam::full_circle(config.angles),
        nu: config.size,
        nv: config.size / 2,
        pixel_size: [pitch, pitch],
        center_offset: [0.0, 0.0],
    };
    let lattice = Lattice::for_box(LatticeKind::Cc, 2.0, 1.0, pitch)?;
    let sampling = Sampling::new(geometry, lattice.clone(), pitch / 2.0)?
        .with_model(crate::model::chord::Model::Chord)?;
    let positions: Vec<[f64; 3]> = (0..lattice.len())
        .map(|p| lattice.position(lattice.texel(p)))
        .collect();
    let (truth, mu): (Vec<f32>, Vec<f32>) = positions.iter().map(scene).unzip();

    // The data: n (A_mu l) + b with n = 1, then Poisson noise.
    let attenuated = EngineOptions {
        attenuation: true,
        ..Default::default()
    };
    let mut projector = Engine::with_options(device, sampling.clone(), attenuated)?;
    projector.set_attenuation(&mu)?;
    let p = projector.forward(&truth)?;
    drop(projector);
    let mean = p.iter().map(|&v| f64::from(v)).sum::<f64>() / p.len() as f64;
    let b_level = (config.background_fraction * mean) as f32;
    let clean: Vec<f64> = p.iter().map(|&v| f64::from(v + b_level)).collect();
    let y: Vec<f32> = crate::model::simulate::poisson_noise(&clean, config.counts, config.seed)?
        .iter()
        .map(|&v| v as f32)
        .collect();
    let background = vec![b_level; y.len()];

    let settings = MlemSettings {
        iterations: config.iterations,
        ..Default::default()
    };
    let cases: [(&'static str, bool, bool); 3] = [
        ("no correction", false, false),
        ("attenuation", true, false),
        ("attenuation + background", true, true),
    ];
    let mut volumes = Vec::new();
    for (name, with_mu, with_b) in cases {
        println!("vkem demo --spect: MLEM, {name}");
        let options = EngineOptions {
            attenuation: with_mu,
            background: with_b,
            ..Default::default()
        };
        let mut engine = Engine::with_options(device, sampling.clone(), options)?;
        if with_mu {
            engine.set_attenuation(&mu)?;
        }
        if with_b {
            engine.set_background(&background)?;
        }
        volumes.push((name, engine.reconstruct(&y, &settings, |_, _| {})?.volume));
    }
    crate::job::options::check_validation(device)?;

    // Figures against the truth.
    let region = |lo: f64, hi: f64| -> Vec<usize> {
        (0..positions.len())
            .filter(|&p| {
                let x = &positions[p];
                let r = x[0].hypot(x[1]);
                let plain = !in_hot_sphere(x) && !DENSE.holds(x) && !LIGHT.holds(x);
                r >= lo && r <= hi && x[2].abs() <= 0.3 && plain
            })
            .collect()
    };
    let (centre, rim) = (region(0.0, 0.25), region(0.55, 0.75));
    // The sphere's core, clear of its staircase edge.
    let hot: Vec<usize> = (0..positions.len())
        .filter(|&p| {
            let d: f64 = (0..3)
                .map(|c| (positions[p][c] - HOT_CENTRE[c]).powi(2))
                .sum();
            d <= (0.6 * HOT_RADIUS).powi(2)
        })
        .collect();
    let cylinder: Vec<usize> = (0..positions.len())
        .filter(|&p| positions[p][0].hypot(positions[p][1]) <= 0.75)
        .collect();
    let mean_of = |v: &[f32], at: &[usize]| {
        at.iter().map(|&p| f64::from(v[p])).sum::<f64>() / at.len().max(1) as f64
    };
    let truth_mean = mean_of(&truth, &cylinder);
    let figures: Vec<Figures> = volumes
        .iter()
        .map(|(name, v)| {
            let se: f64 = cylinder
                .iter()
                .map(|&p| (f64::from(v[p]) - f64::from(truth[p])).powi(2))
                .sum();
            Figures {
                name,
                relative_rmse: (se / cylinder.len() as f64).sqrt() / truth_mean,
                centre_to_rim: mean_of(v, &centre) / mean_of(v, &rim),
                hot_recovery: mean_of(v, &hot) / f64::from(HOT_ACTIVITY),
            }
        })
        .collect();

    // Pictures: the central slices on one window that shows the water
    // (the hot sphere saturates), and a profile through its row.
    let window = (0.0, 1.5);
    let zoom = (320 / config.size).max(1);
    write_grey_png(
        &config.out.join("truth.png"),
        &axial_slice(&lattice, &truth, 0.0, config.size),
        window,
        zoom,
    )?;
    write_grey_png(
        &config.out.join("mu.png"),
        &axial_slice(&lattice, &mu, 0.0, config.size),
        (0.0, DENSE.mu),
        zoom,
    )?;
    let file_of = |name: &str| format!("{}.png", name.replace(" + ", "-").replace(' ', "-"));
    for (name, v) in &volumes {
        let plane = axial_slice(&lattice, v, 0.0, config.size);
        write_grey_png(&config.out.join(file_of(name)), &plane, window, zoom)?;
    }
    let profile = |v: &[f32]| -> Vec<(f64, f64)> {
        (0..4 * config.size)
            .map(|i| {
                let x = -1.0 + (f64::from(i) + 0.5) * 0.5 / f64::from(config.size);
                let value = crate::report::picture::sample_nn(&lattice, v, [x, HOT_CENTRE[1], 0.0]);
                (x, f64::from(value))
            })
            .collect()
    };
    let mut series = vec![Series {
        label: "truth".into(),
        points: profile(&truth),
        colour: [0, 0, 0],
        markers: false,
    }];
    for (k, (name, v)) in volumes.iter().enumerate() {
        series.push(Series {
            label: (*name).into(),
            points: profile(v),
            colour: PALETTE[k],
            markers: false,
        });
    }
    write_plot(
        &config.out.join("profile.png"),
        &format!(
            "central slice, y = {}: the row through the hot sphere",
            HOT_CENTRE[1]
        ),
        "x",
        "activity",
        &series,
    )?;

    // The report.
    let mut table = Table::new(&[
        "reconstruction",
        "relative RMSE",
        "centre / rim (truth 1)",
        "hot sphere recovery",
    ]);
    for f in &figures {
        table.row(&[
            f.name.to_string(),
            format!("{:.3}", f.relative_rmse),
            format!("{:.3}", f.centre_to_rim),
            format!("{:.3}", f.hot_recovery),
        ]);
    }
    let mut md = format!(
        "# vkem demo --spect\n\n\
         A water cylinder (radius {WATER_RADIUS}, mu = {WATER_MU}: 0.15 / cm for the box [-1, 1] \
         standing for 20 cm) holding activity 1, a hot sphere ({}), a cold dense rod (mu = {}) and a \
         light rod (mu = {}, activity {}); CC {}^2 x {} lattice, {} angles of {} x {}, \
         the chord model. Data: n (A_mu l) + b of the truth on the lattice, b = {:.0}% of the mean \
         datum, Poisson noise at {} counts per unit. MLEM, {} iterations from 1.\n\n",
        HOT_ACTIVITY,
        DENSE.mu,
        LIGHT.mu,
        LIGHT_ACTIVITY,
        config.size,
        lattice.dims[2],
        config.angles,
        sampling.geometry.nu,
        sampling.geometry.nv,
        100.0 * config.background_fraction,
        config.counts,
        config.iterations
    );
    md.push_str(&table.finish());
    md.push_str(
        "\nWithout correction the centre is darker than the rim (cupping: its photons \
         cross more water) and every value is low; with the attenuation inside the pair the \
         water is flat; the background, left out, adds a haze that its model removes.\n\n\
         | truth | mu | no correction | attenuation | attenuation + background |\n|---|---|---|---|---|\n\
         | ![](truth.png) | ![](mu.png) | ![](no-correction.png) | ![](attenuation.png) | ![](attenuation-background.png) |\n\n\
         Grey from 0 to 1.5 (the hot sphere saturates).\n\n\
         ![profile](profile.png)\n\n\
         The data come from the reconstruction's own model (the inverse crime), so the corrected \
         images show the corrections at their best.\n",
    );
    crate::io::write_atomic(&config.out.join("report.md"), md.as_bytes())?;
    println!("{}", table_text(&figures));
    println!("wrote {}", config.out.join("report.md").display());
    Ok(figures)
}

fn table_text(figures: &[Figures]) -> String {
    figures
        .iter()
        .map(|f| {
            format!(
                "{:26} relative RMSE {:.3}  centre/rim {:.3}  hot recovery {:.3}",
                f.name, f.relative_rmse, f.centre_to_rim, f.hot_recovery
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

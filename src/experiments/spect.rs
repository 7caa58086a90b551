//! The SPECT scene of `vkem demo --spect` (issue 21): activity in a water
//! cylinder with a hot sphere, a cold dense rod and a light "lung" insert,
//! its attenuated projections blurred by a parallel-hole collimator's
//! depth-dependent response, with a scatter-like background and Poisson
//! noise, reconstructed by MLEM without correction, with the attenuation
//! inside the pair, with the background too, and with the collimator
//! response too. The report shows the cupping of the uncorrected image and
//! its correction, and the resolution the response's model recovers: the
//! central slices, a profile, and a table of errors against the truth.
//!
//! The data are the exact attenuated, depth-resolved integrals of the
//! ellipsoids blurred per depth (`Phantom::project_collimated`, 2 x 2 rays
//! per pixel), not the reconstruction's own model: the truth is the
//! phantom point-sampled on the lattice.

use crate::engine::{Engine, EngineOptions, MlemSettings};
use crate::model::geometry::{ParallelBeam, Sampling};
use crate::model::lattice::{Lattice, LatticeKind};
use crate::model::phantom::{Ellipsoid, Phantom};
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
    /// The collimator's response (sigma0, slope) and the detector face's
    /// distance from the axis; `None`: data without blur, and no run with
    /// the response.
    pub collimator: Option<(f64, f64, f64)>,
    pub seed: u64,
    pub out: PathBuf,
}

impl SpectConfig {
    /// The demo's scene: 40^3, 60 angles, 20 iterations (a minute on
    /// lavapipe), 20% background, a collimator whose sigma is 0.02 at its
    /// face (0.4 pixels) and grows 0.04 per unit of depth (to 2 pixels at
    /// the far rim), the face 1.6 from the axis.
    pub fn demo(out: PathBuf) -> Self {
        SpectConfig {
            size: 40,
            angles: 60,
            iterations: 20,
            counts: 200.0,
            background_fraction: 0.2,
            collimator: Some((0.02, 0.04, 1.6)),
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
const WATER_MU: f64 = 1.5;
/// Rods along z are ellipsoids this long (the lattice is 1 high).
const ROD_LENGTH: f64 = 4.0;
/// A cold dense rod (bone-like): centre, radius, mu.
const DENSE: ([f64; 2], f64, f64) = ([-0.4, 0.25], 0.12, 3.0);
/// A light rod (lung-like): centre, radius, mu, activity.
const LIGHT: ([f64; 2], f64, f64, f64) = ([0.3, -0.35], 0.2, 0.5, 0.3);
/// The hot sphere: centre, radius, activity.
const HOT_CENTRE: [f64; 3] = [0.3, 0.3, 0.0];
const HOT_RADIUS: f64 = 0.16;
const HOT_ACTIVITY: f64 = 4.0;

fn rod(centre: [f64; 2], radius: f64, density: f64) -> Ellipsoid {
    Ellipsoid {
        semi_axes: [radius, radius, ROD_LENGTH],
        centre: [centre[0], centre[1], 0.0],
        phi_degrees: 0.0,
        density,
    }
}

/// The activity and the attenuation as ellipsoid phantoms (densities add
/// where they overlap): water with activity 1, the inserts as differences.
fn scene() -> (Phantom, Phantom) {
    let activity = Phantom {
        ellipsoids: vec![
            rod([0.0, 0.0], WATER_RADIUS, 1.0),
            rod(DENSE.0, DENSE.1, -1.0),
            rod(LIGHT.0, LIGHT.1, LIGHT.3 - 1.0),
            Ellipsoid {
                semi_axes: [HOT_RADIUS; 3],
                centre: HOT_CENTRE,
                phi_degrees: 0.0,
                density: HOT_ACTIVITY - 1.0,
            },
        ],
    };
    let mu = Phantom {
        ellipsoids: vec![
            rod([0.0, 0.0], WATER_RADIUS, WATER_MU),
            rod(DENSE.0, DENSE.1, DENSE.2 - WATER_MU),
            rod(LIGHT.0, LIGHT.1, LIGHT.2 - WATER_MU),
        ],
    };
    (activity, mu)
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
    let (activity, mu_phantom) = scene();
    let to_f32 = |v: Vec<f64>| -> Vec<f32> { v.iter().map(|&x| x as f32).collect() };
    let truth = to_f32(activity.sample(&lattice));
    let mu = to_f32(mu_phantom.sample(&lattice));

    // The data: the exact attenuated line integrals of the ellipsoids
    // (2 x 2 rays per pixel), blurred by the collimator, a uniform
    // background, Poisson noise.
    let collimator = match config.collimator {
        Some((sigma0, slope, radius)) => Some(crate::model::collimator::CollimatorOrbit {
            collimator: crate::model::collimator::Collimator::new(sigma0, slope)?,
            radius,
        }),
        None => None,
    };
    let p = match &collimator {
        Some(o) => activity.project_collimated(
            Some(&mu_phantom),
            &sampling.geometry,
            2,
            o.collimator,
            &[o.radius],
        )?,
        None => activity.project_attenuated(&mu_phantom, &sampling.geometry, 2),
    };
    let mean = p.iter().sum::<f64>() / p.len() as f64;
    let b_level = (config.background_fraction * mean) as f32;
    let clean: Vec<f64> = p.iter().map(|&v| v + f64::from(b_level)).collect();
    let y: Vec<f32> = crate::model::simulate::poisson_noise(&clean, config.counts, config.seed)?
        .iter()
        .map(|&v| v as f32)
        .collect();
    let background = vec![b_level; y.len()];

    let settings = MlemSettings {
        iterations: config.iterations,
        ..Default::default()
    };
    let mut cases: Vec<(&'static str, bool, bool, bool)> = vec![
        ("no correction", false, false, false),
        ("attenuation", true, false, false),
        ("attenuation + background", true, true, false),
    ];
    if collimator.is_some() {
        cases.push(("attenuation + background + collimator", true, true, true));
    }
    let mut volumes = Vec::new();
    for (name, with_mu, with_b, with_c) in cases {
        println!("vkem demo --spect: MLEM, {name}");
        let options = EngineOptions {
            attenuation: with_mu,
            background: with_b,
            collimator: collimator.filter(|_| with_c),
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
                // Water alone: activity 1 and water's mu.
                let plain = truth[p] == 1.0 && mu[p] == WATER_MU as f32;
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
                hot_recovery: mean_of(v, &hot) / HOT_ACTIVITY,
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
        (0.0, DENSE.2 as f32),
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
         the chord model. Data: the exact attenuated line integrals of the ellipsoids (2 x 2 rays per pixel){} \
         plus a uniform background b = {:.0}% of the mean \
         datum, Poisson noise at {} counts per unit. MLEM, {} iterations from 1.\n\n",
        HOT_ACTIVITY,
        DENSE.2,
        LIGHT.2,
        LIGHT.3,
        config.size,
        lattice.dims[2],
        config.angles,
        sampling.geometry.nu,
        sampling.geometry.nv,
        match config.collimator {
            Some((s0, k, r)) => format!(
                ", blurred by a parallel-hole collimator (sigma(d) = sqrt({s0}^2 + ({k} d)^2) at \
                 distance d from its face, {r} from the axis; per thin depth slab, exact)"
            ),
            None => String::new(),
        },
        100.0 * config.background_fraction,
        config.counts,
        config.iterations
    );
    md.push_str(&table.finish());
    md.push_str(
        "\nWithout correction the centre is darker than the rim (cupping: its photons \
         cross more water) and every value is low; with the attenuation inside the pair the \
         water is flat; the background, left out, adds a haze that its model removes; the \
         collimator's response in the pair recovers resolution the blur took (the hot sphere's \
         recovery, its edges).\n\n\
         | truth | mu | no correction | attenuation | attenuation + background | + collimator |\n\
         |---|---|---|---|---|---|\n\
         | ![](truth.png) | ![](mu.png) | ![](no-correction.png) | ![](attenuation.png) | \
         ![](attenuation-background.png) | ![](attenuation-background-collimator.png) |\n\n\
         Grey from 0 to 1.5 (the hot sphere saturates).\n\n\
         ![profile](profile.png)\n\n\
         The data are exact line integrals of the phantom, not the reconstruction's model; \
         the truth is the phantom point-sampled on the lattice.\n",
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
                "{:38} relative RMSE {:.3}  centre/rim {:.3}  hot recovery {:.3}",
                f.name, f.relative_rmse, f.centre_to_rim, f.hot_recovery
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

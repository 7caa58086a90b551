//! The experiment's pictures and curves: RMSE and contrast-noise plots,
//! slices and profiles of every run, and the small-spheres test.

use super::*;

pub(super) fn write_outputs(setup: &Setup, runs: &[Run]) -> Result<()> {
    let (config, judging) = (setup.config, setup.judging);
    let out = &config.out;
    let settings = settings(runs);
    // RMSE per iteration, CSV.
    let mut csv = String::from(
        "setting,lattice,points,iteration,rmse,psnr_db,region_variance,region_rmse,log_likelihood,seconds\n",
    );
    for r in runs {
        for (i, f) in r.figures.iter().enumerate() {
            let (ll, s) = match i.checked_sub(1).and_then(|k| r.records.get(k)) {
                Some(rec) => (
                    format!("{:.10e}", rec.log_likelihood),
                    format!("{:.6}", rec.seconds),
                ),
                None => (String::new(), String::new()),
            };
            writeln!(
                csv,
                "{},{},{},{i},{:.8e},{:.4},{},{},{ll},{s}",
                r.setting,
                r.case.tag,
                r.lattice.len(),
                f.rmse,
                f.psnr_db,
                f.region_variance
                    .map_or(String::new(), |v| format!("{v:.8e}")),
                f.region_rmse.map_or(String::new(), |v| format!("{v:.8e}"))
            )?;
        }
    }
    crate::io::write_atomic(&out.join("rmse.csv"), csv.as_bytes())?;

    // Function-space errors of the final iterates, and contrast recovery
    // against noise per iteration.
    let mut fs = String::from(
        "setting,lattice,points,function_rmse,function_rmse_change,function_grid,smoothed_rmse,smoothed_rmse_change,smoothed_grid\n",
    );
    let mut crc =
        String::from("setting,lattice,iteration,contrast_recovery,background_relative_sd\n");
    for r in runs {
        let (plain, smooth) = r.function;
        writeln!(
            fs,
            "{},{},{},{:.8e},{:.3e},{:.6},{:.8e},{:.3e},{:.6}",
            r.setting,
            r.case.tag,
            r.lattice.len(),
            plain.value,
            plain.change,
            plain.grid_spacing,
            smooth.value,
            smooth.change,
            smooth.grid_spacing
        )?;
        for (i, c) in r.contrast.iter().enumerate() {
            writeln!(
                crc,
                "{},{},{},{:.6e},{:.6e}",
                r.setting,
                r.case.tag,
                i + 1,
                c.contrast_recovery,
                c.background_relative_sd
            )?;
        }
    }
    crate::io::write_atomic(&out.join("function_space.csv"), fs.as_bytes())?;
    crate::io::write_atomic(&out.join("contrast_noise.csv"), crc.as_bytes())?;
    plot_per_setting(
        out,
        runs,
        &settings,
        (
            "contrast-noise",
            "contrast recovery against background noise",
        ),
        ("background relative SD", "contrast recovery"),
        |r| {
            r.contrast
                .iter()
                .map(|c| (c.background_relative_sd, c.contrast_recovery))
                .collect()
        },
    )?;

    // Figure 6: RMSE curves, one plot per noise level.
    plot_per_setting(
        out,
        runs,
        &settings,
        ("rmse", "RMSE per iteration"),
        ("iteration", "RMSE"),
        |r| {
            r.figures
                .iter()
                .enumerate()
                .map(|(i, f)| (i as f64, f.rmse))
                .collect()
        },
    )?;

    // Figure 8: slices and profiles of every run, and of the truths (once,
    // with the first setting's runs).
    let n = config.size;
    let window = judging.window;
    let first_level = settings.first();
    for r in runs {
        let base = format!("{}-{}", r.case.tag, file_tag(&r.setting));
        let slice = picture::axial_slice(&r.lattice, &r.volume, SLICE_Z, n);
        let zoom = (512 / n).max(1);
        picture::write_grey_png(&out.join(format!("slice-{base}.png")), &slice, window, zoom)?;
        if r.case.kind == LatticeKind::Bcc {
            let native = native_slice(&r.lattice, &r.volume, SLICE_Z);
            picture::write_grey_png(
                &out.join(format!("slice-{base}-native.png")),
                &native,
                window,
                zoom,
            )?;
        }
        if first_level == Some(&r.setting) {
            let t = picture::axial_slice(&r.lattice, &r.truth, SLICE_Z, n);
            picture::write_grey_png(
                &out.join(format!("slice-truth-{}.png", r.case.tag)),
                &t,
                window,
                zoom,
            )?;
        }
    }
    let y = judging.profile_y;
    for name in &settings {
        let mut series = vec![Series {
            label: "truth".into(),
            points: profile(|p| setup.object.density(p) as f32, n, y),
            colour: [0, 0, 0],
            markers: false,
        }];
        for (k, r) in runs.iter().filter(|r| &r.setting == name).enumerate() {
            series.push(Series {
                label: r.case.label.to_string(),
                points: profile(|p| picture::sample_nn(&r.lattice, &r.volume, p), n, y),
                colour: PALETTE[k],
                markers: false,
            });
        }
        plot::write_plot(
            &out.join(format!("profile-{}.png", file_tag(name))),
            &format!("profile at y = {y}, z = {SLICE_Z}, {name}"),
            "x",
            "activity",
            &series,
        )?;
    }
    Ok(())
}

/// The runs' settings, in the order they ran.
pub(super) fn settings(runs: &[Run]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for r in runs {
        if !out.contains(&r.setting) {
            out.push(r.setting.clone());
        }
    }
    out
}

/// One plot per setting, `FILE-SETTING.png` titled `TITLE, SETTING`, of
/// one series per lattice: `points` of each run of that setting.
fn plot_per_setting(
    out: &std::path::Path,
    runs: &[Run],
    settings: &[String],
    (file, title): (&str, &str),
    (x, y): (&str, &str),
    points: impl Fn(&Run) -> Vec<(f64, f64)>,
) -> Result<()> {
    for name in settings {
        let series: Vec<Series> = runs
            .iter()
            .filter(|r| &r.setting == name)
            .enumerate()
            .map(|(k, r)| Series {
                label: r.case.label.to_string(),
                points: points(r),
                colour: PALETTE[k],
                markers: true,
            })
            .collect();
        plot::write_plot(
            &out.join(format!("{file}-{}.png", file_tag(name))),
            &format!("{title}, {name}"),
            x,
            y,
            &series,
        )?;
    }
    Ok(())
}

/// The stored even BCC slice nearest to `z`, one texel per pixel (the
/// paper's "same pixel size" view).
fn native_slice(lattice: &Lattice, values: &[f32], z: f64) -> Plane {
    let [nx, ny, nz] = lattice.dims;
    let k = (((z - lattice.origin[2]) / (lattice.spacing / 2.0))
        .round()
        .max(0.0) as u32)
        .min(nz - 1)
        & !1;
    let mut data = Vec::with_capacity((nx * ny) as usize);
    for row in 0..ny {
        let j = ny - 1 - row;
        for i in 0..nx {
            data.push(values[lattice.index([i, j, k])]);
        }
    }
    Plane {
        width: nx,
        height: ny,
        data,
    }
}

/// A profile along x at (y, SLICE_Z), four samples per CC pixel.
fn profile(f: impl Fn([f64; 3]) -> f32, n: u32, y: f64) -> Vec<(f64, f64)> {
    let m = 4 * n;
    (0..m)
        .map(|i| {
            let x = -1.0 + 2.0 * (f64::from(i) + 0.5) / f64::from(m);
            (x, f64::from(f([x, y, SLICE_Z])))
        })
        .collect()
}

/// A setting's name as a file name's part: `PSNR 22.9, RDP beta 0.01`
/// becomes `psnr-22.9-rdp-beta-0.01`.
pub(super) fn file_tag(setting: &str) -> String {
    let mut tag = String::new();
    for c in setting.to_lowercase().chars() {
        if c.is_ascii_alphanumeric() || c == '.' {
            tag.push(c);
        } else if !tag.ends_with('-') {
            tag.push('-');
        }
    }
    tag
}

/// Small-spheres test: noiseless data, CC and BCC at equal density, MIP and
/// emission rendering of each. Returns a Markdown paragraph.
pub(super) fn small_spheres(
    setup: &Setup,
    progress: &mut impl FnMut(&str, u32, u32),
) -> Result<String> {
    let (config, geometry) = (setup.config, &setup.geometry);
    let pitch = 2.0 / f64::from(config.size);
    let phantom = Phantom::small_spheres(pitch);
    let data: Vec<f32> = phantom
        .project(geometry)
        .iter()
        .map(|&v| v as f32)
        .collect();
    let mut text = format!(
        "{} spheres of radius 2 CC spacings, noiseless data, {} iterations:\n\n",
        phantom.ellipsoids.len(),
        config.iterations
    );
    let mut table = Table::new(&["lattice", "RMSE", "images"]);
    for case in &CASES[..2] {
        let lattice = Lattice::for_box(
            case.kind,
            2.0,
            2.0,
            case.kind.comparable_spacing(pitch, false),
        )?;
        let label = format!("small spheres {}", case.label);
        let object = TestObject::Ellipsoids(phantom.clone());
        let (run, _) = reconstruct(setup, &object, lattice, &data, None, None, false, |d, t| {
            progress(&label, d, t)
        })?;
        let n = config.size;
        let zoom = (512 / n).max(1);
        let mip = picture::project_along_y(&run.lattice, &run.volume, n, true);
        let render = picture::project_along_y(&run.lattice, &run.volume, n, false);
        let (mip_name, render_name) = (
            format!("spheres-{}-mip.png", case.tag),
            format!("spheres-{}-render.png", case.tag),
        );
        picture::write_grey_png(&config.out.join(&mip_name), &mip, (0.0, 1.2), zoom)?;
        picture::write_grey_png(
            &config.out.join(&render_name),
            &render,
            picture::range(&render),
            zoom,
        )?;
        table.row(&[
            case.label.to_string(),
            format!("{:.5}", run.final_rmse()),
            format!("![MIP]({mip_name}) ![emission]({render_name})"),
        ]);
    }
    text.push_str(&table.finish());
    Ok(text)
}

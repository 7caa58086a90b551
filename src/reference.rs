//! The f64 CPU reference of every pass: the oracle of the GPU tests.
//!
//! Sample placement and the nearest-neighbour decision are the shared f32
//! functions of [`Sampling`] (the same decisions as the shaders); everything
//! accumulated is f64. The back-projection here is the literal transpose,
//! scattering each ray's value into the cells its samples fall in, while the
//! GPU gathers per lattice point: their agreement checks the gather.

use crate::mlem::{CorrectionPolicy, SafetyCounts};
use crate::model::geometry::Sampling;

/// `p = A l`: for the sampled model `p_i = dt * sum over samples of the
/// basis' value`, for the chord model the sum of the chords' `l_j |ray ∩ cell_j|`.
pub fn forward(sampling: &Sampling, volume: &[f64]) -> Vec<f64> {
    let all: Vec<usize> = (0..sampling.geometry.angles.len()).collect();
    forward_angles(sampling, volume, &all)
}

/// `A_q l` for the rows of the angles `angles` (the other rows are 0).
pub fn forward_angles(sampling: &Sampling, volume: &[f64], angles: &[usize]) -> Vec<f64> {
    forward_angles_with(sampling, volume, angles, None)
}

/// [`forward_angles`] with attenuation: with `transmission` (per angle,
/// every lattice point's `T_k(j)`,
/// [`crate::model::attenuation::transmission_table`]) the entries
/// `a_ij T_k(j)`.
pub fn forward_angles_with(
    sampling: &Sampling,
    volume: &[f64],
    angles: &[usize],
    transmission: Option<&[f64]>,
) -> Vec<f64> {
    assert_eq!(volume.len(), sampling.lattice.len(), "volume size");
    let points = sampling.lattice.len();
    let coefficients;
    let volume = if sampling.kernel.prefiltered() {
        let mut c = volume.to_vec();
        crate::model::kernel::apply_prefilter(sampling.kernel, &mut c, sampling.lattice.dims);
        coefficients = c;
        &coefficients[..]
    } else {
        volume
    };
    let g = &sampling.geometry;
    let mut out = vec![0.0; g.len()];
    for &k in angles {
        for b in 0..g.nv {
            for a in 0..g.nu {
                let mut sum = 0.0;
                let t = transmission.map(|t| &t[k * points..(k + 1) * points]);
                sampling.for_each_matrix_entry(k, a, b, |j, w| {
                    sum += volume[j] * w * t.map_or(1.0, |t| t[j])
                });
                out[(k * g.nv as usize + b as usize) * g.nu as usize + a as usize] = sum;
            }
        }
    }
    out
}

/// `b = A^T c` by scatter.
pub fn back(sampling: &Sampling, projections: &[f64]) -> Vec<f64> {
    let all: Vec<usize> = (0..sampling.geometry.angles.len()).collect();
    back_angles(sampling, projections, &all)
}

/// `A_q^T c` over the rows of the angles `angles`, by scatter.
pub fn back_angles(sampling: &Sampling, projections: &[f64], angles: &[usize]) -> Vec<f64> {
    back_angles_with(sampling, projections, angles, None)
}

/// [`back_angles`] with attenuation (see [`forward_angles_with`]).
pub fn back_angles_with(
    sampling: &Sampling,
    projections: &[f64],
    angles: &[usize],
    transmission: Option<&[f64]>,
) -> Vec<f64> {
    let g = &sampling.geometry;
    let points = sampling.lattice.len();
    assert_eq!(projections.len(), g.len(), "projection size");
    let mut out = vec![0.0; sampling.lattice.len()];
    for &k in angles {
        for b in 0..g.nv {
            for a in 0..g.nu {
                let c = projections[(k * g.nv as usize + b as usize) * g.nu as usize + a as usize];
                let t = transmission.map(|t| &t[k * points..(k + 1) * points]);
                sampling.for_each_matrix_entry(k, a, b, |j, w| {
                    out[j] += c * w * t.map_or(1.0, |t| t[j])
                });
            }
        }
    }
    crate::model::kernel::apply_prefilter(sampling.kernel, &mut out, sampling.lattice.dims);
    out
}

/// Poisson log-likelihood `sum y log p - p` over rays the model sees
/// (`p > 0`); the same terms the GPU sums.
pub fn log_likelihood(measured: &[f64], model: &[f64], policy: &CorrectionPolicy) -> f64 {
    measured
        .iter()
        .zip(model)
        .filter(|(_, &p)| p > f64::from(policy.model_floor))
        .map(|(&y, &p)| if y > 0.0 { y * p.ln() - p } else { -p })
        .sum()
}

/// Result of a CPU MLEM run.
pub struct MlemTrace {
    pub volume: Vec<f64>,
    /// Log-likelihood of the start and of every iterate.
    pub log_likelihood: Vec<f64>,
    pub counts: SafetyCounts,
}

/// The most a BSREM step may raise a point, in units of its value
/// (`BSREM_STEP_CAP` in glsl/update.comp): where a subset barely sees a
/// point (s near 0) the prior's pull times 1 / s would send it off.
const BSREM_STEP_CAP: f64 = 10.0;

/// The multiplicative update `l <- l b / s` with the engine's rules
/// (`glsl/update.comp`): a negative quotient is 0 and counted; a point with
/// `s <= 0` is 0, or with `keep_unseen` (ordered subsets) keeps its value.
///
/// With `penalty` (MAP, one step late: beta / S times the prior's gradient
/// at `l`) the denominator is `s + penalty`, and a point where that is
/// not positive keeps its value. With `relaxation` it is BSREM's step
/// `l + alpha (l / s) (b - s - penalty)` instead, clamped at 0.
fn update(
    l: &mut [f64],
    b: &[f64],
    s: &[f64],
    keep_unseen: bool,
    counts: &mut SafetyCounts,
    penalty: Option<&[f64]>,
    relaxation: Option<f64>,
) {
    for (j, ((lj, bj), sj)) in l.iter_mut().zip(b).zip(s).enumerate() {
        if *sj > 0.0 {
            let p = penalty.map_or(0.0, |p| p[j]);
            if let Some(alpha) = relaxation {
                // glsl/update.comp's cap on a step (in units of l).
                let step = alpha * (*lj / sj) * ((bj - sj) - p);
                *lj += step.min(BSREM_STEP_CAP * *lj);
            } else {
                let den = sj + p;
                if den <= 0.0 {
                    continue;
                }
                *lj = *lj * bj / den;
            }
            if *lj < 0.0 {
                *lj = 0.0;
                counts.negative_updates += 1;
            }
        } else if !keep_unseen {
            *lj = 0.0;
        }
    }
}

/// MLEM with the same safety rules as the GPU engine.
pub fn mlem(
    sampling: &Sampling,
    measured: &[f64],
    initial: f64,
    iterations: u32,
    policy: &CorrectionPolicy,
) -> MlemTrace {
    let sens = back(sampling, &vec![1.0; measured.len()]);
    let mut counts = SafetyCounts::default();
    let mut l: Vec<f64> = sens
        .iter()
        .map(|&s| if s > 0.0 { initial } else { 0.0 })
        .collect();
    counts.unseen_lattice_points = sens.iter().filter(|&&s| s <= 0.0).count() as u64;
    let mut ll = Vec::new();
    for _ in 0..iterations {
        let p = forward(sampling, &l);
        ll.push(log_likelihood(measured, &p, policy));
        let c: Vec<f64> = measured
            .iter()
            .zip(&p)
            .map(|(&y, &p)| policy.correction(y, p, &mut counts))
            .collect();
        let b = back(sampling, &c);
        update(&mut l, &b, &sens, false, &mut counts, None, None);
    }
    ll.push(log_likelihood(measured, &forward(sampling, &l), policy));
    MlemTrace {
        volume: l,
        log_likelihood: ll,
        counts,
    }
}

/// The terms of the data model beyond `A l` (DESIGN section 12): per-ray
/// factors `n`, an additive background `b` and attenuation inside `A`
/// (its transmission table), `ybar = n (A_mu l) + b`; none is `n = 1`,
/// `b = 0`, `mu = 0`.
#[derive(Clone, Debug, Default)]
pub struct DataTerms {
    pub factors: Option<Vec<f64>>,
    pub background: Option<Vec<f64>>,
    pub transmission: Option<Vec<f64>>,
    /// An image-space PSF C: the pair is `A C` and `C A^T`.
    pub psf: Option<crate::model::psf::Psf>,
    /// The collimator-detector response, in the sampling's view order.
    pub response: Option<crate::model::collimator::DetectorResponse>,
    /// MAP by one-step-late: the prior, whose gradient at the estimate a
    /// sub-iteration starts from joins its sensitivity (`glsl/update.comp`).
    pub prior: Option<crate::model::prior::Prior>,
    /// BSREM's relaxed additive update (with or without the prior).
    pub bsrem: Option<crate::model::prior::Relaxation>,
}

impl DataTerms {
    fn n(&self, i: usize) -> f64 {
        self.factors.as_ref().map_or(1.0, |n| n[i])
    }

    fn b(&self, i: usize) -> f64 {
        self.background.as_ref().map_or(0.0, |b| b[i])
    }

    /// `ybar = n p + b`.
    pub fn expected(&self, model: &[f64]) -> Vec<f64> {
        model
            .iter()
            .enumerate()
            .map(|(i, &p)| self.n(i) * p + self.b(i))
            .collect()
    }

    /// `sum_i (y_i log ybar_i - ybar_i)` over the measured rays (`n > 0`)
    /// whose `ybar` is above the floor; the terms the GPU sums.
    pub fn log_likelihood(
        &self,
        measured: &[f64],
        model: &[f64],
        policy: &CorrectionPolicy,
    ) -> f64 {
        let ybar = self.expected(model);
        (0..measured.len())
            .filter(|&i| self.n(i) > 0.0 && ybar[i] > f64::from(policy.model_floor))
            .map(|i| {
                let y = measured[i];
                if y > 0.0 {
                    y * ybar[i].ln() - ybar[i]
                } else {
                    -ybar[i]
                }
            })
            .sum()
    }
}

/// OSEM with the engine's subsets ([`crate::mlem::subsets`]) and rules:
/// points no ray sees (full sensitivity 0) start and stay at 0; a point
/// that subset q does not see (`s_q = 0`) keeps its value in that
/// sub-iteration. `iterations` full iterations of S sub-iterations; the
/// trace's log-likelihood holds that of the start and of every full
/// iterate. S = 1 is [`mlem`].
pub fn osem(
    sampling: &Sampling,
    measured: &[f64],
    initial: f64,
    iterations: u32,
    subsets: u32,
    policy: &CorrectionPolicy,
) -> MlemTrace {
    let plain = DataTerms::default();
    osem_with(
        sampling, measured, &plain, initial, iterations, subsets, policy,
    )
}

/// [`osem`] for the data model `ybar = n (A l) + b`: the correction is
/// `n y / ybar`, each subset's sensitivity `A_q^T n`.
pub fn osem_with(
    sampling: &Sampling,
    measured: &[f64],
    terms: &DataTerms,
    initial: f64,
    iterations: u32,
    subsets: u32,
    policy: &CorrectionPolicy,
) -> MlemTrace {
    let order =
        crate::mlem::subsets::ordered_subsets(sampling.geometry.angles.len() as u32, subsets)
            .expect("subsets");
    let t = terms.transmission.as_deref();
    let all: Vec<usize> = (0..sampling.geometry.angles.len()).collect();
    let blur = |v: Vec<f64>| match &terms.psf {
        Some(psf) => psf.apply(&sampling.lattice, &v).expect("PSF"),
        None => v,
    };
    let forward = |l: &[f64], angles: &[usize]| {
        let l = blur(l.to_vec());
        match &terms.response {
            Some(r) => forward_angles_collimated(sampling, &l, angles, t, r),
            None => forward_angles_with(sampling, &l, angles, t),
        }
    };
    let back = |c: &[f64], angles: &[usize]| {
        blur(match &terms.response {
            Some(r) => back_angles_collimated(sampling, c, angles, t, r),
            None => back_angles_with(sampling, c, angles, t),
        })
    };
    let weights: Vec<f64> = (0..measured.len()).map(|i| terms.n(i)).collect();
    let sens = back(&weights, &all);
    let sens_q: Vec<Vec<f64>> = order.iter().map(|q| back(&weights, q)).collect();
    let mut counts = SafetyCounts::default();
    let mut l: Vec<f64> = sens
        .iter()
        .map(|&s| if s > 0.0 { initial } else { 0.0 })
        .collect();
    let ll_of = |l: &[f64]| terms.log_likelihood(measured, &forward(l, &all), policy);
    let mut ll = vec![ll_of(&l)];
    let (nu, nv) = (sampling.geometry.nu as usize, sampling.geometry.nv as usize);
    for iteration in 0..iterations {
        let relaxation = terms.bsrem.map(|r| r.at(iteration));
        for (q, angles) in order.iter().enumerate() {
            let p = forward(&l, angles);
            let mut c = vec![0.0; measured.len()];
            for &k in angles {
                for i in k * nu * nv..(k + 1) * nu * nv {
                    let (n, ybar) = (terms.n(i), terms.n(i) * p[i] + terms.b(i));
                    c[i] = policy.model_correction(measured[i], n, ybar, &mut counts);
                }
            }
            let b = back(&c, angles);
            let keep_unseen = order.len() > 1;
            let penalty = terms.prior.map(|prior| {
                let weight = prior.beta / order.len() as f64;
                crate::model::prior::gradient(&prior, &sampling.lattice, &l)
                    .iter()
                    .map(|g| weight * g)
                    .collect::<Vec<f64>>()
            });
            update(
                &mut l,
                &b,
                &sens_q[q],
                keep_unseen,
                &mut counts,
                penalty.as_deref(),
                relaxation,
            );
        }
        ll.push(ll_of(&l));
    }
    MlemTrace {
        volume: l,
        log_likelihood: ll,
        counts,
    }
}

/// The point weights of depth plane b of `response` in every view (angle
/// major, the transmission table's layout), times the transmission where
/// there is one.
fn plane_weights(
    sampling: &Sampling,
    response: &crate::model::collimator::DetectorResponse,
    b: u32,
    transmission: Option<&[f64]>,
) -> Vec<f64> {
    let lattice = &sampling.lattice;
    let points = lattice.len();
    let mut w = Vec::with_capacity(points * sampling.geometry.angles.len());
    for (k, &theta) in sampling.geometry.angles.iter().enumerate() {
        let (sin, cos) = theta.sin_cos();
        for p in 0..points {
            let x = lattice.position(lattice.texel(p));
            let (lower, weights) = response.planes_of(x[1] * cos - x[0] * sin);
            let share = if lower == b {
                weights[0]
            } else if lower + 1 == b {
                weights[1]
            } else {
                0.0
            };
            w.push(share * transmission.map_or(1.0, |t| t[k * points + p]));
        }
    }
    w
}

/// The forward projection with the collimator-detector response (twin of
/// the planes in glsl/forward.comp and glsl/detector_response.comp):
/// `p_k = sum_b K_kb A_k W_kb l`, with the transmission where given.
pub fn forward_angles_collimated(
    sampling: &Sampling,
    volume: &[f64],
    angles: &[usize],
    transmission: Option<&[f64]>,
    response: &crate::model::collimator::DetectorResponse,
) -> Vec<f64> {
    let g = &sampling.geometry;
    let (nu, nv) = (g.nu as usize, g.nv as usize);
    let per = nu * nv;
    let mut out = vec![0.0; g.len()];
    for b in 0..response.planes {
        let w = plane_weights(sampling, response, b, transmission);
        let q = forward_angles_with(sampling, volume, angles, Some(&w));
        for &k in angles {
            let blurred = response.blur(k, b, &q[k * per..(k + 1) * per], [nu, nv], false);
            for (o, v) in out[k * per..(k + 1) * per].iter_mut().zip(blurred) {
                *o += v;
            }
        }
    }
    out
}

/// The transpose of [`forward_angles_collimated`]: `sum_b W_kb A_k^T
/// K_kb^T r_k` over the views `angles`.
pub fn back_angles_collimated(
    sampling: &Sampling,
    projections: &[f64],
    angles: &[usize],
    transmission: Option<&[f64]>,
    response: &crate::model::collimator::DetectorResponse,
) -> Vec<f64> {
    let g = &sampling.geometry;
    let (nu, nv) = (g.nu as usize, g.nv as usize);
    let per = nu * nv;
    let mut out = vec![0.0; sampling.lattice.len()];
    for b in 0..response.planes {
        let mut r = vec![0.0; g.len()];
        for &k in angles {
            let blurred = response.blur(k, b, &projections[k * per..(k + 1) * per], [nu, nv], true);
            r[k * per..(k + 1) * per].copy_from_slice(&blurred);
        }
        let w = plane_weights(sampling, response, b, transmission);
        for (o, v) in out
            .iter_mut()
            .zip(back_angles_with(sampling, &r, angles, Some(&w)))
        {
            *o += v;
        }
    }
    out
}

/// The unmatched voxel-driven back-projection (twin of
/// `glsl/backproject_voxel.comp`): bilinear interpolation of each projection
/// at every lattice point's (u, v), times cell volume / pixel area.
pub fn back_voxel_driven(sampling: &Sampling, projections: &[f64]) -> Vec<f64> {
    let g = &sampling.geometry;
    assert_eq!(projections.len(), g.len(), "projection size");
    let lattice = &sampling.lattice;
    let [du, dv] = g.pixel_size;
    let weight = lattice.cell_volume() / (du * dv);
    let (nu, nv) = (i64::from(g.nu), i64::from(g.nv));
    let (u0, v0) = (g.u(0), g.v(0));
    (0..lattice.len())
        .map(|j| {
            let x = lattice.position(lattice.texel(j));
            let fb = (x[2] - v0) / dv;
            let b0 = fb.floor() as i64;
            let wb = fb - b0 as f64;
            let mut acc = 0.0;
            for (k, &theta) in g.angles.iter().enumerate() {
                let (s, c) = theta.sin_cos();
                let fa = (x[0] * c + x[1] * s - u0) / du;
                let a0 = fa.floor() as i64;
                let wa = fa - a0 as f64;
                let px = |a: i64, b: i64| {
                    if a < 0 || b < 0 || a >= nu || b >= nv {
                        0.0
                    } else {
                        projections[((k as i64 * nv + b) * nu + a) as usize]
                    }
                };
                acc += (1.0 - wb) * ((1.0 - wa) * px(a0, b0) + wa * px(a0 + 1, b0))
                    + wb * ((1.0 - wa) * px(a0, b0 + 1) + wa * px(a0 + 1, b0 + 1));
            }
            weight * acc
        })
        .collect()
}

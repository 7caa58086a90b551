//! The compute pipelines of one problem: which shader variant runs each
//! pass (looked up in the table build.rs generates from the pass table,
//! [`PASS_VARIANTS`]), what it reads and writes, with the safety rules'
//! numbers as specialisation constants.

use super::recording::{Access, Pass};
use super::shaders::{BindingUse, PassVariant, ShaderVariant, PASS_VARIANTS};
use crate::mlem::CorrectionPolicy;
use crate::model::chord::Model;
use crate::model::kernel::{BackProjector, Kernel};
use crate::model::lattice::LatticeKind;
use crate::vk::{ComputePipeline, Device, PipelineLayout};
use anyhow::{anyhow, Result};
use std::collections::HashMap;
use std::sync::Arc;

/// What decides the pipelines: the lattice, the forward kernel, the
/// back-projector and the forward model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PairKey {
    pub lattice: LatticeKind,
    pub kernel: Kernel,
    pub back: BackProjector,
    pub model: Model,
}

impl PairKey {
    /// Every pass an engine of this pair dispatches: those of the pass
    /// table with a variant for it, in the table's order.
    pub fn passes(self) -> Vec<Pass> {
        let mut passes: Vec<Pass> = Vec::new();
        for row in PASS_VARIANTS {
            if self.runs(row, row.pass) && !passes.contains(&row.pass) {
                passes.push(row.pass);
            }
        }
        passes
    }

    /// Whether `row` runs `pass` for this pair.
    fn runs(self, row: &PassVariant, pass: Pass) -> bool {
        row.pass == pass
            && row.lattice.is_none_or(|l| l == self.lattice)
            && row.kernels.is_none_or(|k| k.contains(&self.kernel))
            && row.back.is_none_or(|b| b == self.back)
            && row.model.is_none_or(|m| m == self.model)
    }

    /// The variant that runs `pass` for this pair.
    pub fn variant(self, pass: Pass) -> Result<ShaderVariant> {
        let mut rows = PASS_VARIANTS.iter().filter(|row| self.runs(row, pass));
        let row = rows.next().ok_or_else(|| {
            anyhow!(
                "no shader variant runs {pass:?} for the {} kernel on {:?} with the {} \
                 back-projector and the {} model",
                self.kernel.name(),
                self.lattice,
                self.back.name(),
                self.model.name()
            )
        })?;
        debug_assert!(
            rows.next().is_none(),
            "two variants for {pass:?} of {self:?}"
        );
        Ok(row.variant)
    }

    /// What `pass` reads and writes for this pair: its variant's bindings
    /// as reflected from the SPIR-V (which the build checked against the
    /// pass table's declaration), host data included (never written).
    pub fn access(self, pass: Pass) -> Result<Access> {
        let variant = self.variant(pass)?;
        let of = |keep: fn(&BindingUse) -> bool| {
            variant
                .uses
                .iter()
                .filter(|u| keep(u))
                .map(|u| u.resource)
                .collect()
        };
        Ok((of(|u| u.read), of(|u| u.written)))
    }
}

/// What every pipeline of an engine is specialised for: the scene's terms
/// (constant_id 8, 9, 10 and 12 of glsl/include/pass_constants.glsl), so that
/// a pipeline without a term carries none of its code, and whether the
/// update sums the projection total of what it leaves (constant_id 11 of
/// glsl/update.comp; MLEM with the zero-ray skip), whose workgroup barriers
/// would otherwise make lavapipe run every update as coroutines.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct EngineConstants {
    pub attenuation: bool,
    pub psf: bool,
    pub collimator: bool,
    pub update_projection_total: bool,
    /// A per-view geometry (constant_id 12 of pass_constants.glsl).
    pub view_frames: bool,
    /// The prior's kind (0 none, 1 quadratic, 2 relative difference) and
    /// the relative difference's gamma and epsilon (constant_id 13 to 15).
    pub prior: u32,
    pub prior_gamma: f32,
    pub prior_epsilon: f32,
    /// The update's weight of the gradient, beta / subsets (constant_id 16).
    pub prior_beta: f32,
    /// The update is BSREM's (constant_id 17).
    pub bsrem: bool,
}

impl EngineConstants {
    /// The specialisation entries: (constant_id, VkBool32).
    fn entries(self) -> [(u32, [u8; 4]); 10] {
        let flag = |on: bool| u32::from(on).to_le_bytes();
        [
            (8, flag(self.attenuation)),
            (9, flag(self.psf)),
            (10, flag(self.collimator)),
            (11, flag(self.update_projection_total)),
            (12, flag(self.view_frames)),
            (13, self.prior.to_le_bytes()),
            (14, self.prior_gamma.to_le_bytes()),
            (15, self.prior_epsilon.to_le_bytes()),
            (16, self.prior_beta.to_le_bytes()),
            (17, flag(self.bsrem)),
        ]
    }
}

/// One pipeline per pass of a pair.
pub(crate) struct Pipelines {
    by_pass: HashMap<Pass, ComputePipeline>,
}

impl Pipelines {
    /// Builds the pipeline of every pass of `pair` that the problem can
    /// dispatch (`dispatched`: the PSF's and the transmission's only where
    /// the problem has them, so that no engine pays for compiling them
    /// otherwise), specialised for the engine's constants.
    pub(crate) fn new(
        device: &Arc<Device>,
        layout: &PipelineLayout,
        pair: PairKey,
        scene: EngineConstants,
        dispatched: impl Fn(Pass) -> bool,
    ) -> Result<Self> {
        let policy = CorrectionPolicy::default();
        let mut by_pass = HashMap::new();
        for pass in pair.passes().into_iter().filter(|&p| dispatched(p)) {
            let variant = pair.variant(pass)?;
            // An entry whose id a shader lacks has no effect (Vulkan 1.1,
            // VkSpecializationMapEntry).
            let mut constants: Vec<(u32, [u8; 4])> = scene.entries().to_vec();
            if pass == Pass::Correction {
                constants.push((0, policy.model_floor.to_le_bytes()));
                constants.push((1, policy.ratio_cap.to_le_bytes()));
            }
            let pipeline =
                ComputePipeline::new(device, layout, variant.name, variant.spirv, &constants)?;
            by_pass.insert(pass, pipeline);
        }
        Ok(Pipelines { by_pass })
    }

    pub(crate) fn get(&self, pass: Pass) -> &ComputePipeline {
        self.by_pass
            .get(&pass)
            .unwrap_or_else(|| panic!("{pass:?} is not a pass of this engine's pair"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::shaders::ALL;
    use crate::engine::Resource;

    fn pairs() -> Vec<PairKey> {
        let mut v = Vec::new();
        for lattice in [LatticeKind::Cc, LatticeKind::Bcc] {
            for &kernel in Kernel::available(lattice) {
                for back in [BackProjector::Matched, BackProjector::VoxelDriven] {
                    for model in [Model::Sampled, Model::Chord] {
                        // The chord model is nearest neighbour's only.
                        if model == Model::Chord && kernel != Kernel::Nearest {
                            continue;
                        }
                        v.push(PairKey {
                            lattice,
                            kernel,
                            back,
                            model,
                        });
                    }
                }
            }
        }
        v
    }

    #[test]
    fn every_pass_of_every_pair_has_one_variant_and_every_variant_serves_a_pair() {
        let mut used = std::collections::HashSet::new();
        for pair in pairs() {
            for pass in pair.passes() {
                let variant = pair.variant(pass).unwrap();
                let matching = PASS_VARIANTS
                    .iter()
                    .filter(|row| pair.runs(row, pass))
                    .count();
                assert_eq!(matching, 1, "{pass:?} of {pair:?}");
                // A variant that binds nothing was reflected wrongly.
                assert!(!variant.uses.is_empty(), "{}", variant.name);
                // Host data is read, never written.
                let (_, writes) = pair.access(pass).unwrap();
                assert!(writes.iter().all(|r| !r.is_host_data()), "{}", variant.name);
                used.insert(variant.name);
            }
        }
        // Every compiled variant serves some pair.
        for v in ALL {
            assert!(used.contains(v.name), "{} runs no pass", v.name);
        }
    }

    /// The pass lists the table gives, against the rules they encode: the
    /// column forms with CC (or BCC) nearest neighbour, the opposite pairs
    /// with the matched chord model, the prefilters with their kernels.
    #[test]
    fn a_pairs_passes_follow_from_the_table() {
        for pair in pairs() {
            let passes = pair.passes();
            let has = |p: Pass| passes.contains(&p);
            let nn = pair.kernel == Kernel::Nearest;
            let matched = pair.back == BackProjector::Matched;
            let cc = pair.lattice == LatticeKind::Cc;
            for p in [
                Pass::Forward,
                Pass::Backproject,
                Pass::Sensitivity,
                Pass::Correction,
                Pass::Update,
                Pass::Metrics,
            ] {
                assert!(has(p), "{pair:?} lacks {p:?}");
            }
            assert_eq!(has(Pass::ProjectionTotal), matched, "{pair:?}");
            assert_eq!(has(Pass::ForwardColumns), cc && nn, "{pair:?}");
            assert_eq!(has(Pass::BinRows), cc && nn && matched, "{pair:?}");
            assert_eq!(has(Pass::GatherColumns), !cc && nn && matched, "{pair:?}");
            let chord = pair.model == Model::Chord;
            assert_eq!(has(Pass::MirrorModel), nn && matched && chord, "{pair:?}");
            let prefilter = pair.kernel.prefiltered();
            use super::super::recording::{ChebyshevStep, PrefilterTarget};
            let coefficients = if cc {
                Pass::Prefilter(PrefilterTarget::Coefficients, 2)
            } else {
                Pass::Chebyshev(PrefilterTarget::Coefficients, ChebyshevStep::Last)
            };
            let gathers = if cc {
                Pass::Prefilter(PrefilterTarget::Sensitivity, 0)
            } else {
                Pass::Chebyshev(PrefilterTarget::Backprojection, ChebyshevStep::Odd)
            };
            assert_eq!(has(coefficients), prefilter, "{pair:?}");
            assert_eq!(has(gathers), prefilter && matched, "{pair:?}");
        }
    }

    /// The build's check of the SPIR-V against the pass table, on a real
    /// variant's reflected uses with one access planted: a write the row
    /// declares as a read, a read it does not declare, a write of host
    /// data, another workgroup; and a declaration no variant has.
    #[test]
    fn the_builds_check_catches_a_planted_wrong_access() {
        use super::super::pass_table::{undeclared, unused_declarations, PASSES};
        let pair = PairKey {
            lattice: LatticeKind::Cc,
            kernel: Kernel::Nearest,
            back: BackProjector::Matched,
            model: Model::Sampled,
        };
        let variant = pair.variant(Pass::Forward).unwrap();
        let row = &PASSES[variant.row];
        assert_eq!((row.pass, row.file), ("Forward", variant.file));
        let uses: Vec<(usize, bool, bool)> = variant
            .uses
            .iter()
            .map(|u| (u.resource as usize, u.read, u.written))
            .collect();
        let shape = variant.workgroup;
        assert!(undeclared(row, variant.name, &uses, shape).is_empty());
        let planted = |resource: Resource, read: bool, written: bool| {
            let mut uses = uses.clone();
            uses.retain(|u| u.0 != resource as usize);
            uses.push((resource as usize, read, written));
            undeclared(row, variant.name, &uses, shape)
        };
        // The forward pass starts writing the measurements it reads.
        let problems = planted(Resource::Measured, true, true);
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert!(problems[0].contains("writes Measured"), "{problems:?}");
        // It starts reading the ratios.
        let problems = planted(Resource::Ratio, true, false);
        assert!(problems[0].contains("reads Ratio"), "{problems:?}");
        // Host data may be read by anyone and written by no one.
        assert!(planted(Resource::ChordTable, true, false).is_empty());
        let problems = planted(Resource::AngleTable, true, true);
        assert!(problems[0].contains("writes AngleTable"), "{problems:?}");
        // Another workgroup than the row's.
        let problems = undeclared(row, variant.name, &uses, [4, 4, 4]);
        assert!(problems[0].contains("workgroup"), "{problems:?}");
        // Over every variant of the row, each declaration is used; without
        // the ones that read the volume (all but the prefiltered kernels',
        // which sample the coefficients only, and no occupancy), those
        // reads are declared in vain.
        let all: Vec<Vec<(usize, bool, bool)>> = ALL
            .iter()
            .filter(|v| v.row == variant.row)
            .map(|v| {
                v.uses
                    .iter()
                    .map(|u| (u.resource as usize, u.read, u.written))
                    .collect()
            })
            .collect();
        let lists: Vec<&[(usize, bool, bool)]> = all.iter().map(Vec::as_slice).collect();
        assert!(unused_declarations(row, &lists).is_empty());
        let without: Vec<&[(usize, bool, bool)]> = lists
            .iter()
            .copied()
            .filter(|u| !u.iter().any(|x| x.0 == Resource::Volume as usize))
            .collect();
        assert!(!without.is_empty());
        let problems = unused_declarations(row, &without);
        assert_eq!(problems.len(), 2, "{problems:?}");
        assert!(problems[0].contains("Volume as read"), "{problems:?}");
        assert!(
            problems[1].contains("SliceOccupancy as read"),
            "{problems:?}"
        );
    }

    #[test]
    fn reflection_sees_what_the_passes_bind() {
        let pair = PairKey {
            lattice: LatticeKind::Bcc,
            kernel: Kernel::Nearest,
            back: BackProjector::Matched,
            model: Model::Sampled,
        };
        let forward = pair.variant(Pass::Forward).unwrap();
        let uses: Vec<_> = forward
            .uses
            .iter()
            .map(|u| (u.resource, u.read, u.written))
            .collect();
        assert_eq!(
            uses,
            [
                (Resource::SamplingConstants, true, false),
                (Resource::AngleTable, true, false),
                (Resource::Volume, true, false),
                (Resource::SliceOccupancy, true, false),
                (Resource::Measured, true, false),
                (Resource::Model, false, true),
                (Resource::Transmission, true, false),
                (Resource::Coefficients, true, false),
                (Resource::PlaneProjections, true, true),
                (Resource::CollimatorKernels, true, false),
                (Resource::ViewTable, true, false),
            ]
        );
        let sensitivity = pair.variant(Pass::Sensitivity).unwrap();
        assert!(sensitivity
            .uses
            .iter()
            .all(|u| u.resource != Resource::Ratio && u.resource != Resource::Backprojection));
        // The chord model's passes read the chord table; the sampled ones do not.
        let chord = PairKey {
            model: Model::Chord,
            ..pair
        };
        for pass in [Pass::Forward, Pass::Backproject, Pass::Sensitivity] {
            let v = chord.variant(pass).unwrap();
            assert!(v.name.ends_with("_CHORD"), "{}", v.name);
            assert!(
                v.uses
                    .iter()
                    .any(|u| u.resource == Resource::ChordTable && u.read && !u.written),
                "{}",
                v.name
            );
        }
        assert!(!uses.iter().any(|u| u.0 == Resource::ChordTable));
    }

    #[test]
    fn a_kernel_without_a_variant_is_an_error_not_a_panic() {
        let pair = PairKey {
            lattice: LatticeKind::Bcc,
            kernel: Kernel::CubicBspline,
            back: BackProjector::Matched,
            model: Model::Sampled,
        };
        let e = pair.variant(Pass::Forward).unwrap_err().to_string();
        assert!(e.contains("cubic") && e.contains("Bcc"), "{e}");
    }
}

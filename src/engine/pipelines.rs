//! The compute pipelines of one problem: which shader variant runs each
//! pass (looked up in the table build.rs generates, [`PASS_VARIANTS`]), with
//! the safety rules' numbers as specialisation constants, and
//! the check that a variant binds only what its pass declares.

use super::recording::{ChebyshevStep, Pass, PrefilterTarget};
use super::shaders::{PassVariant, ShaderVariant, PASS_VARIANTS};
use crate::mlem::CorrectionPolicy;
use crate::model::chord::Model;
use crate::model::kernel::{BackProjector, Kernel, Prefilter};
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
    /// Every pass an engine of this pair dispatches.
    pub fn passes(self) -> Vec<Pass> {
        let mut passes = vec![
            Pass::Forward,
            Pass::Backproject,
            Pass::Sensitivity,
            Pass::Correction,
            Pass::Update,
            Pass::Metrics,
        ];
        // The zero-ray skip's log-likelihood needs s = A^T 1.
        if self.back == BackProjector::Matched {
            passes.push(Pass::ProjectionTotal);
        }
        // CC nearest neighbour's separable forms (recording.rs chooses).
        if self.lattice == LatticeKind::Cc && self.kernel == Kernel::Nearest {
            passes.push(Pass::ForwardColumns);
            if self.back == BackProjector::Matched {
                passes.extend([
                    Pass::BinRows,
                    Pass::GatherBinned,
                    Pass::BinOnes,
                    Pass::GatherBinnedSensitivity,
                ]);
            }
        }
        if self.lattice == LatticeKind::Bcc
            && self.kernel == Kernel::Nearest
            && self.back == BackProjector::Matched
        {
            passes.extend([Pass::GatherColumns, Pass::GatherColumnsSensitivity]);
        }
        // Opposite angles share a projection and a gather (chord model).
        if self.kernel == Kernel::Nearest
            && self.back == BackProjector::Matched
            && self.model == Model::Chord
        {
            passes.extend([Pass::MirrorModel, Pass::FoldRatios]);
        }
        // The matched transpose of a prefiltered pair filters its gathers too.
        let mut targets = vec![PrefilterTarget::Coefficients];
        if self.back == BackProjector::Matched {
            targets.extend([
                PrefilterTarget::Backprojection,
                PrefilterTarget::Sensitivity,
            ]);
        }
        for target in targets {
            match self.kernel.prefilter() {
                Some(Prefilter::CubicSpline) => {
                    passes.extend((0..3).map(|axis| Pass::Prefilter(target, axis)))
                }
                Some(Prefilter::QuinticBox) => passes.extend(
                    [
                        ChebyshevStep::First,
                        ChebyshevStep::Second,
                        ChebyshevStep::Odd,
                        ChebyshevStep::Even,
                        ChebyshevStep::Last,
                    ]
                    .map(|step| Pass::Chebyshev(target, step)),
                ),
                None => {}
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
}

/// The bindings `variant` uses beyond what `pass` declares
/// ([`Pass::access`]): a read of a resource the pass does not list as read,
/// a write it does not list as written, or a write of host data. Empty when
/// the declaration covers the shader, so that the barriers derived from it
/// cover every hazard.
pub fn undeclared_uses(pass: Pass, variant: &ShaderVariant) -> Vec<String> {
    let (reads, writes) = pass.access();
    let mut problems = Vec::new();
    for u in variant.uses {
        if u.written && (u.resource.is_host_data() || !writes.contains(&u.resource)) {
            problems.push(format!(
                "{} writes {:?}, which {pass:?} does not declare as written",
                variant.name, u.resource
            ));
        }
        if u.read && !u.resource.is_host_data() && !reads.contains(&u.resource) {
            problems.push(format!(
                "{} reads {:?}, which {pass:?} does not declare as read",
                variant.name, u.resource
            ));
        }
    }
    problems
}

/// One pipeline per pass of a pair.
pub(crate) struct Pipelines {
    by_pass: HashMap<Pass, ComputePipeline>,
}

impl Pipelines {
    /// Builds the pipeline of every pass of `pair`.
    pub(crate) fn new(
        device: &Arc<Device>,
        layout: &PipelineLayout,
        pair: PairKey,
    ) -> Result<Self> {
        let policy = CorrectionPolicy::default();
        let mut by_pass = HashMap::new();
        for pass in pair.passes() {
            let variant = pair.variant(pass)?;
            let mut constants: Vec<(u32, [u8; 4])> = Vec::new();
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
    use crate::engine::shaders::{BindingUse, ALL};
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
    fn every_pass_of_every_pair_has_one_variant_that_binds_only_what_it_declares() {
        let mut used = std::collections::HashSet::new();
        for pair in pairs() {
            for pass in pair.passes() {
                let variant = pair.variant(pass).unwrap();
                let matching = PASS_VARIANTS
                    .iter()
                    .filter(|row| pair.runs(row, pass))
                    .count();
                assert_eq!(matching, 1, "{pass:?} of {pair:?}");
                let problems = undeclared_uses(pass, &variant);
                assert!(problems.is_empty(), "{pair:?}: {problems:#?}");
                // A variant that binds nothing was reflected wrongly.
                assert!(!variant.uses.is_empty(), "{}", variant.name);
                used.insert(variant.name);
            }
        }
        // Every compiled variant serves some pair.
        for v in ALL {
            assert!(used.contains(v.name), "{} runs no pass", v.name);
        }
    }

    /// `pass`'s variant for `pair` with one binding use added or changed:
    /// what `undeclared_uses` says of it.
    fn planted(
        pair: PairKey,
        pass: Pass,
        resource: Resource,
        read: bool,
        written: bool,
    ) -> Vec<String> {
        let variant = pair.variant(pass).unwrap();
        assert!(undeclared_uses(pass, &variant).is_empty());
        let mut uses: Vec<BindingUse> = variant
            .uses
            .iter()
            .copied()
            .filter(|u| u.resource != resource)
            .collect();
        uses.push(BindingUse {
            resource,
            read,
            written,
        });
        let planted = ShaderVariant {
            uses: Box::leak(uses.into_boxed_slice()),
            ..variant
        };
        undeclared_uses(pass, &planted)
    }

    #[test]
    fn a_planted_undeclared_access_is_caught() {
        let pair = PairKey {
            lattice: LatticeKind::Cc,
            kernel: Kernel::Nearest,
            back: BackProjector::Matched,
            model: Model::Sampled,
        };
        // The forward pass starts reading the ratios.
        let problems = planted(pair, Pass::Forward, Resource::Ratio, true, false);
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert!(problems[0].contains("reads Ratio"), "{problems:?}");
        // It starts writing the volume it reads.
        let problems = planted(pair, Pass::Forward, Resource::Volume, true, true);
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert!(problems[0].contains("writes Volume"), "{problems:?}");
        // Host data may be read by anyone and written by no one.
        let problems = planted(pair, Pass::Update, Resource::AngleTable, true, true);
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert!(problems[0].contains("writes AngleTable"), "{problems:?}");
        assert!(planted(pair, Pass::Update, Resource::AngleTable, true, false).is_empty());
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

//! The operations of a recording and the one function that derives the
//! barriers between them ([`plan_barriers`]).

use super::pass::{Pass, PassConstants};
use super::Resource;
use ash::vk;

/// What an operation reads and what it writes.
pub type Access = (Vec<Resource>, Vec<Resource>);

/// One recorded operation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Op {
    Dispatch {
        pass: Pass,
        groups: [u32; 3],
        constants: PassConstants,
    },
    /// Fill a buffer with zeros (transfer).
    Clear(Resource),
    /// Copy `depth` z-slices of image `src` from `src_z` into image `dst`
    /// at `dst_z` (transfer): the subsets' sensitivities to and from their
    /// stack.
    Copy {
        src: Resource,
        src_z: u32,
        dst: Resource,
        dst_z: u32,
        depth: u32,
    },
    /// Write timestamp query `n` once all earlier work is done.
    Timestamp(u32),
}

impl Op {
    /// What the operation reads and writes; a dispatch's, as `pass_access`
    /// says of its pass.
    fn access(&self, pass_access: &impl Fn(Pass) -> Access) -> Access {
        match self {
            Op::Dispatch { pass, .. } => pass_access(*pass),
            Op::Clear(
                r @ (Resource::Counters
                | Resource::LogLikelihood
                | Resource::SliceOccupancy
                | Resource::ProjectionTotals),
            ) => (vec![], vec![*r]),
            Op::Clear(r) => panic!("only buffers of statistics are cleared, not {r:?}"),
            Op::Copy { src, dst, .. } => (vec![*src], vec![*dst]),
            Op::Timestamp(_) => (vec![], vec![]),
        }
    }

    fn stage(&self) -> vk::PipelineStageFlags {
        match self {
            Op::Dispatch { .. } => vk::PipelineStageFlags::COMPUTE_SHADER,
            Op::Clear(_) | Op::Copy { .. } => vk::PipelineStageFlags::TRANSFER,
            Op::Timestamp(_) => vk::PipelineStageFlags::empty(),
        }
    }

    fn write_access(&self) -> vk::AccessFlags {
        match self {
            Op::Dispatch { .. } => vk::AccessFlags::SHADER_WRITE,
            Op::Clear(_) | Op::Copy { .. } => vk::AccessFlags::TRANSFER_WRITE,
            Op::Timestamp(_) => vk::AccessFlags::empty(),
        }
    }
}

/// A global memory barrier before an operation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Barrier {
    pub src_stage: vk::PipelineStageFlags,
    pub dst_stage: vk::PipelineStageFlags,
    pub src_access: vk::AccessFlags,
    pub dst_access: vk::AccessFlags,
}

/// For each operation, the barrier that must precede it (if any).
///
/// A barrier is placed before an operation that reads or writes a resource
/// written since the last barrier (read-after-write, write-after-write), or
/// writes one read since then (write-after-read, an execution dependency).
/// It waits for every stage that ran since the last barrier and makes their
/// writes visible to both stages vkem records, compute and transfer: a
/// barrier forgets the accesses it covers, so it must order them before
/// every later operation, also a transfer that writes what a dispatch read
/// (the slice occupancy's clear after the forward projection that read it).
///
/// `pass_access` gives each pass's reads and writes: the reflected access
/// of the variant that runs it ([`super::super::PairKey::access`]).
pub fn plan_barriers(ops: &[Op], pass_access: impl Fn(Pass) -> Access) -> Vec<Option<Barrier>> {
    let mut written: Vec<Resource> = Vec::new();
    let mut read: Vec<Resource> = Vec::new();
    let mut stages = vk::PipelineStageFlags::empty();
    let mut writes = vk::AccessFlags::empty();
    let mut plan = Vec::with_capacity(ops.len());
    for op in ops {
        let (reads, writes_now) = op.access(&pass_access);
        let hazard = reads.iter().any(|r| written.contains(r))
            || writes_now
                .iter()
                .any(|r| written.contains(r) || read.contains(r));
        if hazard {
            plan.push(Some(Barrier {
                src_stage: stages,
                dst_stage: vk::PipelineStageFlags::COMPUTE_SHADER
                    | vk::PipelineStageFlags::TRANSFER,
                src_access: writes,
                dst_access: vk::AccessFlags::SHADER_READ
                    | vk::AccessFlags::SHADER_WRITE
                    | vk::AccessFlags::TRANSFER_READ
                    | vk::AccessFlags::TRANSFER_WRITE,
            }));
            written.clear();
            read.clear();
            stages = vk::PipelineStageFlags::empty();
            writes = vk::AccessFlags::empty();
        } else {
            plan.push(None);
        }
        if !op.stage().is_empty() {
            stages |= op.stage();
        }
        if !writes_now.is_empty() {
            writes |= op.write_access();
        }
        read.extend_from_slice(&reads);
        written.extend_from_slice(&writes_now);
    }
    plan
}

//! The machine's own bounds, for the roofline (BENCHMARKS.md): three small
//! compute shaders (`glsl/probe/`) timed with the device's timestamps, each
//! run a few times and the best kept:
//! - `fma`: independent vec4 multiply-add chains, the FP32 rate;
//! - `stream`: dst = 2 src + 1 through storage buffers, the bandwidth;
//! - `image_loads`: column sums of an r32f storage image, the rate of the
//!   texel loads every projector pass makes.
//!
//! They run outside the pass table: nothing here touches an engine.

use crate::vk::{
    BindingKind, Bound, Buffer, Commands, ComputePipeline, DescriptorSet, Device, Image3d,
    PipelineLayout, Timestamps,
};
use anyhow::{bail, Context as _, Result};
use ash::vk;
use gpu_allocator::MemoryLocation;
use std::sync::Arc;

mod spirv {
    include!(concat!(env!("OUT_DIR"), "/probes.rs"));
}

/// What the machine reaches on the three probes.
#[derive(Clone, Copy, Debug)]
pub struct Bounds {
    /// FP32 operations per second (an FMA counts 2).
    pub flops_per_second: f64,
    /// Bytes read plus written per second through storage buffers.
    pub buffer_bytes_per_second: f64,
    /// r32f storage-image texel loads per second.
    pub image_loads_per_second: f64,
}

/// The sizes the probes run at: large enough that a dispatch takes
/// milliseconds on a CPU driver, small enough for any device.
#[derive(Clone, Copy, Debug)]
pub struct ProbeSizes {
    /// Invocations of `fma` and its loop's iterations.
    pub fma_invocations: u32,
    pub fma_iterations: u32,
    /// vec4s `stream` copies (16 bytes each way).
    pub stream_vec4s: u32,
    /// The image `image_loads` reads.
    pub image: [u32; 3],
    /// Runs of each probe; the fastest counts.
    pub repeats: u32,
}

impl ProbeSizes {
    /// Sizes for a CPU driver (lavapipe): each run of a probe tens to
    /// hundreds of milliseconds, long against the timer and the scheduler.
    pub const CPU: ProbeSizes = ProbeSizes {
        fma_invocations: 1 << 14,
        fma_iterations: 1 << 12,
        stream_vec4s: 1 << 22,
        image: [256, 256, 128],
        repeats: 5,
    };
    /// Sizes for a discrete GPU: enough work to fill it.
    pub const GPU: ProbeSizes = ProbeSizes {
        fma_invocations: 1 << 22,
        fma_iterations: 1 << 12,
        stream_vec4s: 1 << 26,
        image: [512, 512, 512],
        repeats: 5,
    };
}

/// One probe's pipeline and set, dispatched `groups` with a 4-byte push constant.
struct Probe {
    layout: PipelineLayout,
    pipeline: ComputePipeline,
    set: DescriptorSet,
}

impl Probe {
    fn new(
        device: &Arc<Device>,
        name: &'static str,
        spirv: &[u8],
        kinds: &[BindingKind],
        bound: &[Bound],
    ) -> Result<Probe> {
        let layout = PipelineLayout::new(device, kinds, 4)?;
        let pipeline = ComputePipeline::new(device, &layout, name, spirv, &[])?;
        let set = DescriptorSet::new(device, &layout, bound)?;
        Ok(Probe {
            layout,
            pipeline,
            set,
        })
    }

    /// The fastest of `repeats` timed dispatches, in seconds.
    fn best_seconds(
        &self,
        device: &Arc<Device>,
        commands: &mut Commands,
        push: u32,
        groups: [u32; 3],
        repeats: u32,
    ) -> Result<f64> {
        let Some(period_ns) = device.timestamp_period_ns else {
            bail!("the device has no compute timestamps: the probes cannot be timed");
        };
        let timestamps = Timestamps::new(device, 2)?;
        let d = &device.raw;
        let mut best = f64::INFINITY;
        for _ in 0..repeats.max(1) {
            let cmd = commands.begin()?;
            // SAFETY: `cmd` is recording on this device; the pipeline, its
            // layout, set and the query pool are live and no other
            // submission uses them (submit_and_wait waits for this one).
            unsafe {
                d.cmd_reset_query_pool(cmd, timestamps.pool, 0, 2);
                d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, self.pipeline.raw);
                d.cmd_bind_descriptor_sets(
                    cmd,
                    vk::PipelineBindPoint::COMPUTE,
                    self.layout.raw,
                    0,
                    &[self.set.raw],
                    &[],
                );
                d.cmd_push_constants(
                    cmd,
                    self.layout.raw,
                    vk::ShaderStageFlags::COMPUTE,
                    0,
                    &push.to_le_bytes(),
                );
                d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::TOP_OF_PIPE, timestamps.pool, 0);
                d.cmd_dispatch(cmd, groups[0], groups[1], groups[2]);
                d.cmd_write_timestamp(
                    cmd,
                    vk::PipelineStageFlags::BOTTOM_OF_PIPE,
                    timestamps.pool,
                    1,
                );
            }
            commands.submit_and_wait("a probe")?;
            let t = timestamps.read(2)?;
            let seconds = t[1].saturating_sub(t[0]) as f64 * period_ns * 1e-9;
            best = best.min(seconds);
        }
        if best.is_nan() || best <= 0.0 {
            bail!("a probe took no measurable time: make it larger");
        }
        Ok(best)
    }
}

fn storage_buffer(device: &Arc<Device>, name: &str, bytes: u64) -> Result<Buffer> {
    Buffer::new(
        device,
        name,
        bytes,
        vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
        MemoryLocation::GpuOnly,
    )
}

/// Runs the three probes on `device` at `sizes`.
pub fn measure(device: &Arc<Device>, sizes: ProbeSizes) -> Result<Bounds> {
    let mut commands = Commands::new(device)?;
    use BindingKind::{Storage, StorageImage};

    let sink = storage_buffer(device, "probe sink", 4 * u64::from(sizes.fma_invocations))?;
    let fma = Probe::new(
        device,
        "probe fma",
        spirv::FMA,
        &[Storage],
        &[Bound::Buffer(&sink)],
    )?;
    let groups = sizes.fma_invocations.div_ceil(64);
    let seconds = fma.best_seconds(
        device,
        &mut commands,
        sizes.fma_iterations,
        [groups, 1, 1],
        sizes.repeats,
    )?;
    // 8 vec4 FMAs per iteration: 32 FMAs, 64 flops.
    let flops = f64::from(groups * 64) * f64::from(sizes.fma_iterations) * 64.0;
    let flops_per_second = flops / seconds;

    let bytes = 16 * u64::from(sizes.stream_vec4s);
    let src = storage_buffer(device, "probe source", bytes)?;
    let dst = storage_buffer(device, "probe destination", bytes)?;
    let stream = Probe::new(
        device,
        "probe stream",
        spirv::STREAM,
        &[Storage, Storage],
        &[Bound::Buffer(&src), Bound::Buffer(&dst)],
    )?;
    // Enough groups for every core, few enough that each strides a while.
    let seconds = stream.best_seconds(
        device,
        &mut commands,
        sizes.stream_vec4s,
        [1024, 1, 1],
        sizes.repeats,
    )?;
    let buffer_bytes_per_second = 2.0 * bytes as f64 / seconds;

    let [nx, ny, nz] = sizes.image;
    let image = Image3d::new(device, "probe image", sizes.image)?;
    let column_sums = storage_buffer(device, "probe column sums", 4 * u64::from(nx * ny))?;
    clear_to_general(device, &mut commands, &image)?;
    let loads = Probe::new(
        device,
        "probe image_loads",
        spirv::IMAGE_LOADS,
        &[StorageImage, Storage],
        &[Bound::Image(&image), Bound::Buffer(&column_sums)],
    )?;
    let seconds = loads
        .best_seconds(
            device,
            &mut commands,
            0,
            [nx.div_ceil(8), ny.div_ceil(8), 1],
            sizes.repeats,
        )
        .context("the image-load probe")?;
    let image_loads_per_second = f64::from(nx) * f64::from(ny) * f64::from(nz) / seconds;

    Ok(Bounds {
        flops_per_second,
        buffer_bytes_per_second,
        image_loads_per_second,
    })
}

/// Moves the probe image to GENERAL and fills it with ones.
fn clear_to_general(device: &Arc<Device>, commands: &mut Commands, image: &Image3d) -> Result<()> {
    let cmd = commands.begin()?;
    let to_general = image.to_general(
        vk::ImageLayout::UNDEFINED,
        vk::AccessFlags::empty(),
        vk::AccessFlags::TRANSFER_WRITE,
    );
    let cleared = image.to_general(
        vk::ImageLayout::GENERAL,
        vk::AccessFlags::TRANSFER_WRITE,
        vk::AccessFlags::SHADER_READ,
    );
    let d = &device.raw;
    // SAFETY: `cmd` is recording; the image is live and unused by any
    // other submission; the barriers order the clear before the loads.
    unsafe {
        d.cmd_pipeline_barrier(
            cmd,
            vk::PipelineStageFlags::TOP_OF_PIPE,
            vk::PipelineStageFlags::TRANSFER,
            vk::DependencyFlags::empty(),
            &[],
            &[],
            &[to_general],
        );
        d.cmd_clear_color_image(
            cmd,
            image.raw,
            vk::ImageLayout::GENERAL,
            &vk::ClearColorValue {
                float32: [1.0, 0.0, 0.0, 0.0],
            },
            &[Image3d::range()],
        );
        d.cmd_pipeline_barrier(
            cmd,
            vk::PipelineStageFlags::TRANSFER,
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::DependencyFlags::empty(),
            &[],
            &[],
            &[cleared],
        );
    }
    commands.submit_and_wait("clearing the probe image")
}

//! Command pools and buffers, fenced submission, timestamp queries.

use super::Device;
use anyhow::{Context as _, Result};
use ash::vk;
use std::sync::Arc;

/// What to try after a submission failed, by the cause Vulkan gives.
/// A device fault with its hint, typed for [`crate::error::kind`].
fn fault(message: String) -> anyhow::Error {
    crate::error::DeviceFault(message).into()
}

pub fn fault_hint(e: vk::Result) -> &'static str {
    match e {
        vk::Result::ERROR_OUT_OF_DEVICE_MEMORY | vk::Result::ERROR_OUT_OF_HOST_MEMORY => {
            "out of memory: try a smaller lattice, detector or number of angles, or a device \
             with more memory (`vkem info` lists them)"
        }
        vk::Result::ERROR_DEVICE_LOST => {
            "the device was lost (a driver reset, often a watchdog ending a long submit): try \
             fewer --iterations-per-submit, a larger step or another device; files already \
             written are intact"
        }
        _ => "try another device (`vkem info` lists them) or a smaller problem",
    }
}

/// A command pool with one primary command buffer and a fence for its
/// submissions. Reset and re-recorded for each submission.
pub struct Commands {
    device: Arc<Device>,
    pool: vk::CommandPool,
    pub(crate) buffer: vk::CommandBuffer,
    fence: vk::Fence,
}

impl Commands {
    pub fn new(device: &Arc<Device>) -> Result<Self> {
        let info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(device.queue_family)
            .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
        // SAFETY: valid create info on a live device.
        let pool = unsafe { device.raw.create_command_pool(&info, None) }
            .context("vkCreateCommandPool failed")?;
        let mut cmds = Commands {
            device: device.clone(),
            pool,
            buffer: vk::CommandBuffer::null(),
            fence: vk::Fence::null(),
        };
        let info = vk::CommandBufferAllocateInfo::default()
            .command_pool(pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        // SAFETY: the pool is live.
        cmds.buffer = unsafe { device.raw.allocate_command_buffers(&info) }
            .context("vkAllocateCommandBuffers failed")?[0];
        // SAFETY: valid create info.
        cmds.fence = unsafe {
            device
                .raw
                .create_fence(&vk::FenceCreateInfo::default(), None)
        }
        .context("vkCreateFence failed")?;
        Ok(cmds)
    }

    /// Resets the buffer and begins recording a one-time submission.
    pub fn begin(&mut self) -> Result<vk::CommandBuffer> {
        // SAFETY: the buffer is not pending (every submit waits on the fence).
        unsafe {
            self.device
                .raw
                .reset_command_buffer(self.buffer, vk::CommandBufferResetFlags::empty())?;
            self.device.raw.begin_command_buffer(
                self.buffer,
                &vk::CommandBufferBeginInfo::default()
                    .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )?;
        }
        Ok(self.buffer)
    }

    /// Ends recording, submits and waits for completion.
    pub fn submit_and_wait(&mut self, what: &str) -> Result<()> {
        let buffers = [self.buffer];
        let submit = [vk::SubmitInfo::default().command_buffers(&buffers)];
        // SAFETY: the buffer is in the recording state and records only
        // objects that outlive this call; the fence is unsignalled; the
        // queue's lock is held for the submit.
        unsafe {
            self.device
                .raw
                .end_command_buffer(self.buffer)
                .with_context(|| format!("recording {what} failed"))?;
            let queue = self.device.lock_queue();
            self.device
                .raw
                .queue_submit(self.device.queue, &submit, self.fence)
                .map_err(|e| fault(format!("submitting {what} failed: {e}; {}", fault_hint(e))))?;
            drop(queue);
            let waited = self
                .device
                .raw
                .wait_for_fences(&[self.fence], true, u64::MAX);
            self.device.raw.reset_fences(&[self.fence])?;
            waited
                .map_err(|e| fault(format!("waiting for {what} failed: {e}; {}", fault_hint(e))))?;
        }
        Ok(())
    }
}

impl Drop for Commands {
    fn drop(&mut self) {
        // SAFETY: submissions are always waited for, so nothing is pending.
        unsafe {
            self.device.raw.destroy_fence(self.fence, None);
            self.device.raw.destroy_command_pool(self.pool, None);
        }
    }
}

/// A pool of timestamp queries.
pub struct Timestamps {
    device: Arc<Device>,
    pub(crate) pool: vk::QueryPool,
    pub count: u32,
}

impl Timestamps {
    pub fn new(device: &Arc<Device>, count: u32) -> Result<Self> {
        let info = vk::QueryPoolCreateInfo::default()
            .query_type(vk::QueryType::TIMESTAMP)
            .query_count(count);
        // SAFETY: valid create info.
        let pool = unsafe { device.raw.create_query_pool(&info, None) }
            .context("vkCreateQueryPool failed")?;
        Ok(Timestamps {
            device: device.clone(),
            pool,
            count,
        })
    }

    /// Reads `n` results (ticks) after the submission that wrote them completed.
    pub fn read(&self, n: u32) -> Result<Vec<u64>> {
        let mut out = vec![0u64; n as usize];
        // SAFETY: the queries were reset and written by a completed submission.
        unsafe {
            self.device.raw.get_query_pool_results(
                self.pool,
                0,
                &mut out,
                vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
            )
        }
        .context("reading timestamps failed")?;
        Ok(out)
    }
}

impl Drop for Timestamps {
    fn drop(&mut self) {
        // SAFETY: no submission using the pool is pending.
        unsafe { self.device.raw.destroy_query_pool(self.pool, None) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_say_what_to_try() {
        assert!(fault_hint(vk::Result::ERROR_OUT_OF_DEVICE_MEMORY).contains("smaller lattice"));
        assert!(fault_hint(vk::Result::ERROR_DEVICE_LOST).contains("--iterations-per-submit"));
        assert!(fault_hint(vk::Result::ERROR_UNKNOWN).contains("another device"));
    }
}

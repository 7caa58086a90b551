//! The memory plan of one problem: the bytes and the extent of every
//! resource the engine would allocate (from the resource table's size
//! rules, `resources::Problem::extent`), set against the device's
//! heap, its binding and allocation limits and the user's memory budget,
//! before anything is allocated. `vkem reconstruct --plan` prints it; an
//! engine checks it first, so that a problem that does not fit is refused
//! with the resource at fault named.

use super::resources::{Extent, Problem, Resource};
use super::table::{ResourceKind, ResourceRow, Size};
use crate::vk::{AdapterInfo, Device};
use anyhow::{bail, Result};
use std::fmt::Write as _;

/// The device's limits a plan is checked against.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DeviceLimits {
    pub device: String,
    /// The largest device-local heap.
    pub heap_bytes: u64,
    /// What the user allows (`--max-device-memory`), where less than the heap.
    pub budget_bytes: Option<u64>,
    pub max_image_dimension_3d: u32,
    pub max_storage_buffer_range: u32,
    pub max_uniform_buffer_range: u32,
    pub max_allocation_bytes: u64,
}

impl DeviceLimits {
    /// The limits of `info`, with an optional budget in bytes.
    pub fn of(info: &AdapterInfo, budget_bytes: Option<u64>) -> DeviceLimits {
        DeviceLimits {
            device: info.name.clone(),
            heap_bytes: info.heap_bytes,
            budget_bytes,
            max_image_dimension_3d: info.limits.max_image_dimension3_d,
            max_storage_buffer_range: info.limits.max_storage_buffer_range,
            max_uniform_buffer_range: info.limits.max_uniform_buffer_range,
            max_allocation_bytes: info.max_allocation_bytes,
        }
    }

    /// The bytes the resources together may take: the heap, or the
    /// budget where it is smaller.
    pub fn usable_bytes(&self) -> u64 {
        self.budget_bytes
            .map_or(self.heap_bytes, |b| b.min(self.heap_bytes))
    }
}

/// One resource's line of the plan.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PlannedResource {
    /// The table's name (the Rust variant).
    pub name: &'static str,
    /// What it holds, in the error messages' words.
    pub label: &'static str,
    pub kind: ResourceKind,
    /// Texels per axis (an image) or bytes (a buffer).
    pub extent: Extent,
    /// Its values' bytes (4 per texel).
    pub bytes: u64,
    /// The device memory it takes: its memory requirements on the device
    /// (drivers pad images' rows and slices), or `bytes` where a limit
    /// already refuses it.
    pub device_bytes: u64,
    /// Sized for this problem, not a 1-texel or 4-byte stand-in for a term
    /// the problem does not use.
    pub used: bool,
    /// The first of the device's limits it exceeds, in words.
    pub exceeds: Option<String>,
}

impl PlannedResource {
    /// Its kind in words: "image", "storage buffer" or "uniform buffer".
    pub fn kind_name(&self) -> &'static str {
        kind_name(self.kind)
    }
}

/// Every resource of one problem with its bytes, and the device's limits.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MemoryPlan {
    pub resources: Vec<PlannedResource>,
    pub limits: DeviceLimits,
    /// Where the problem is split into z-slabs (src/engine/slabs.rs), how:
    /// the resources are then one window's.
    pub split: Option<SplitSummary>,
}

/// A split's shape, for the plan's reader.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SplitSummary {
    pub slabs: u32,
    /// The devices the slabs are spread over.
    pub devices: u32,
    /// Storage slices and detector rows each window holds.
    pub window_slices: u32,
    pub window_rows: u32,
    /// The most slices one slab owns, and the whole problem's.
    pub owned_slices: u32,
    pub slices: u32,
}

/// Bytes in binary units, as people read them (3 significant digits).
pub fn human_bytes(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < UNITS.len() {
        value /= 1024.0;
        unit += 1;
    }
    if unit == 0 {
        format!("{bytes} B")
    } else {
        format!("{value:.3} {}", UNITS[unit])
    }
}

/// A byte count as the command line takes it: a whole number with an
/// optional unit, binary (K, M, G, T, KiB, MiB, GiB, TiB) or decimal (kB,
/// MB, GB, TB); a bare number is bytes.
pub fn parse_bytes(text: &str) -> Result<u64> {
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (number, unit) = t.split_at(split);
    let scale: u64 = match unit.trim() {
        "" | "B" => 1,
        "K" | "KiB" => 1 << 10,
        "M" | "MiB" => 1 << 20,
        "G" | "GiB" => 1 << 30,
        "T" | "TiB" => 1 << 40,
        "kB" | "KB" => 1_000,
        "MB" => 1_000_000,
        "GB" => 1_000_000_000,
        "TB" => 1_000_000_000_000,
        other => bail!(
            "{text:?}: unknown unit {other:?} (expected B, K, M, G, T, KiB, MiB, GiB, TiB, kB, \
             MB, GB or TB)"
        ),
    };
    let value: f64 = number
        .parse()
        .map_err(|_| anyhow::anyhow!("{text:?}: expected a number of bytes, such as 512MiB"))?;
    let bytes = value * scale as f64;
    if !(bytes.is_finite() && bytes >= 1.0 && bytes < u64::MAX as f64) {
        bail!("{text:?}: expected at least 1 byte");
    }
    Ok(bytes as u64)
}

fn kind_name(kind: ResourceKind) -> &'static str {
    match kind {
        ResourceKind::UniformBuffer => "uniform buffer",
        ResourceKind::StorageBuffer => "storage buffer",
        ResourceKind::StorageImage => "image",
    }
}

fn extent_text(extent: Extent) -> String {
    match extent {
        Extent::Image([x, y, z]) => format!("{x} x {y} x {z}"),
        Extent::Buffer(b) => format!("{b} bytes"),
    }
}

/// The first limit of `limits` a resource of `kind` and `extent` taking
/// `bytes` of memory exceeds.
fn exceeded(
    kind: ResourceKind,
    extent: Extent,
    bytes: u64,
    limits: &DeviceLimits,
) -> Option<String> {
    if let Extent::Image(dims) = extent {
        let max = limits.max_image_dimension_3d;
        for (axis, n) in ["x", "y", "z"].iter().zip(dims) {
            if n > max {
                return Some(format!(
                    "{n} texels along {axis}, beyond maxImageDimension3D = {max}"
                ));
            }
        }
    }
    let range = match kind {
        ResourceKind::StorageBuffer => {
            Some(("maxStorageBufferRange", limits.max_storage_buffer_range))
        }
        ResourceKind::UniformBuffer => {
            Some(("maxUniformBufferRange", limits.max_uniform_buffer_range))
        }
        ResourceKind::StorageImage => None,
    };
    if let Some((name, range)) = range {
        if extent.bytes() > u64::from(range) {
            return Some(format!(
                "{} bound as one range, beyond {name} = {}",
                human_bytes(extent.bytes()),
                human_bytes(u64::from(range))
            ));
        }
    }
    if bytes > limits.max_allocation_bytes {
        return Some(format!(
            "{} in one allocation, beyond maxMemoryAllocationSize = {}",
            human_bytes(bytes),
            human_bytes(limits.max_allocation_bytes)
        ));
    }
    None
}

impl MemoryPlan {
    /// The plan of `problem` on a device with `limits`; `requirement`
    /// gives the device memory of a row's resource of an extent within the
    /// limits (its memory requirements).
    pub(crate) fn of(
        problem: &Problem,
        limits: DeviceLimits,
        requirement: &mut dyn FnMut(&ResourceRow, Extent) -> Result<u64>,
    ) -> Result<MemoryPlan> {
        let resources = Resource::ALL
            .iter()
            .map(|&r| {
                let row = r.row();
                let extent = problem.extent(r);
                // A stand-in is the smallest extent the rule gives for a
                // term the problem does not use.
                let used = match row.size {
                    Size::LatticeIf(_)
                    | Size::ProjectionsIf(_)
                    | Size::SliceBinsIf(_)
                    | Size::SubsetStack
                    | Size::PlaneProjections => extent != Extent::Image([1, 1, 1]),
                    Size::PointsByAnglesIf(_) => extent != Extent::Buffer(4),
                    _ => true,
                };
                let bytes = extent.bytes();
                // Only a resource within the limits is asked of the device.
                let device_bytes = match exceeded(row.kind, extent, bytes, &limits) {
                    None => requirement(row, extent)?,
                    Some(_) => bytes,
                };
                // Padding can take an allocation past its limit.
                let exceeds = exceeded(row.kind, extent, device_bytes, &limits);
                Ok(PlannedResource {
                    name: row.name,
                    label: row.label,
                    kind: row.kind,
                    extent,
                    bytes,
                    device_bytes,
                    used,
                    exceeds,
                })
            })
            .collect::<Result<_>>()?;
        Ok(MemoryPlan {
            resources,
            limits,
            split: None,
        })
    }

    /// The plan of `problem` on `device`, with the user's budget: each
    /// resource's memory requirements asked of the device.
    pub(crate) fn on_device(
        device: &Device,
        problem: &Problem,
        budget_bytes: Option<u64>,
    ) -> Result<MemoryPlan> {
        Self::of(
            problem,
            DeviceLimits::of(&device.info, budget_bytes),
            &mut |row, extent| super::resources::memory_bytes(device, row, extent),
        )
    }

    /// Device memory of every resource together.
    pub fn total_bytes(&self) -> u64 {
        self.resources.iter().map(|r| r.device_bytes).sum()
    }

    /// The host-visible staging buffer of the largest transfer (one at a
    /// time: uploads and downloads each take one for their resource and
    /// give it back).
    pub fn staging_bytes(&self) -> u64 {
        self.resources.iter().map(|r| r.bytes).max().unwrap_or(0)
    }

    /// Whether every resource fits its limits and all of them the heap
    /// (and the budget).
    pub fn fits(&self) -> bool {
        self.check().is_ok()
    }

    /// Refuses a plan that does not fit, naming the resource and the limit
    /// (or, for the total, the largest resources and what could shrink).
    pub fn check(&self) -> Result<()> {
        if let Some(r) = self.resources.iter().find(|r| r.exceeds.is_some()) {
            bail!(
                "the {} ({}, {} {}) does not fit the device {}: {}",
                r.label,
                r.name,
                kind_name(r.kind),
                extent_text(r.extent),
                self.limits.device,
                r.exceeds.as_deref().unwrap_or_default()
            );
        }
        let total = self.total_bytes();
        let usable = self.limits.usable_bytes();
        if total > usable {
            let mut largest: Vec<&PlannedResource> = self.resources.iter().collect();
            largest.sort_by_key(|r| std::cmp::Reverse(r.device_bytes));
            let named: Vec<String> = largest
                .iter()
                .take(3)
                .map(|r| format!("the {} {}", r.label, human_bytes(r.device_bytes)))
                .collect();
            let limit = match self.limits.budget_bytes {
                Some(b) if b < self.limits.heap_bytes => {
                    format!("--max-device-memory {}", human_bytes(b))
                }
                _ => format!(
                    "the device's largest heap ({}, {})",
                    self.limits.device,
                    human_bytes(self.limits.heap_bytes)
                ),
            };
            bail!(
                "the problem needs {} ({total} bytes) of device memory, beyond {limit}; the \
                 largest resources: {} (vkem reconstruct --plan lists them all)",
                human_bytes(total),
                named.join(", ")
            );
        }
        Ok(())
    }

    /// The plan as Markdown: the device's limits, a table of the resources
    /// the problem uses (largest first) and the verdict.
    pub fn to_markdown(&self) -> String {
        let l = &self.limits;
        let mut s = String::new();
        let _ = writeln!(s, "# Memory plan\n");
        let _ = writeln!(s, "Device: {}", l.device);
        let _ = writeln!(
            s,
            "- largest device-local heap: {}",
            human_bytes(l.heap_bytes)
        );
        if let Some(b) = l.budget_bytes {
            let _ = writeln!(s, "- --max-device-memory: {}", human_bytes(b));
        }
        let _ = writeln!(s, "- maxImageDimension3D: {}", l.max_image_dimension_3d);
        let _ = writeln!(
            s,
            "- maxStorageBufferRange: {}",
            human_bytes(u64::from(l.max_storage_buffer_range))
        );
        let _ = writeln!(
            s,
            "- maxMemoryAllocationSize: {}\n",
            human_bytes(l.max_allocation_bytes)
        );
        let _ = writeln!(
            s,
            "| resource | holds | kind | extent | values | device memory | limit |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|");
        let mut used: Vec<&PlannedResource> = self.resources.iter().filter(|r| r.used).collect();
        used.sort_by(|a, b| b.device_bytes.cmp(&a.device_bytes).then(a.name.cmp(b.name)));
        for r in &used {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} |",
                r.name,
                r.label,
                kind_name(r.kind),
                extent_text(r.extent),
                human_bytes(r.bytes),
                human_bytes(r.device_bytes),
                r.exceeds.as_deref().unwrap_or("ok")
            );
        }
        let stand_ins = self.resources.len() - used.len();
        let total = self.total_bytes();
        let _ = writeln!(
            s,
            "\nTotal: {} ({total} bytes) on the device, of {} usable ({} unused terms held as \
             stand-ins of 1 texel or 4 bytes, counted); the largest transfer's staging buffer: \
             {} of host-visible memory, one at a time.",
            human_bytes(total),
            human_bytes(l.usable_bytes()),
            stand_ins,
            human_bytes(self.staging_bytes())
        );
        let _ = match (self.check(), &self.split) {
            (Ok(()), None) => writeln!(s, "\nFits: yes, as one slab."),
            (Ok(()), Some(w)) => writeln!(
                s,
                "\nFits: yes, as {} slabs streamed through {}, the resources above being one \
                 window's: {} of the {} storage slices (a slab owns at most {}, the rest is \
                 its halo) and {} detector rows.",
                w.slabs,
                match w.devices {
                    1 => "the device".to_string(),
                    d => format!("{d} devices (a window engine on each)"),
                },
                w.window_slices,
                w.slices,
                w.owned_slices,
                w.window_rows
            ),
            (Err(e), _) => writeln!(s, "\nFits: no. {e}"),
        };
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_counts_parse_with_binary_and_decimal_units() {
        assert_eq!(parse_bytes("4096").unwrap(), 4096);
        assert_eq!(parse_bytes("512MiB").unwrap(), 512 << 20);
        assert_eq!(parse_bytes("512M").unwrap(), 512 << 20);
        assert_eq!(parse_bytes("2G").unwrap(), 2 << 30);
        assert_eq!(parse_bytes("1.5GiB").unwrap(), 3 << 29);
        assert_eq!(parse_bytes("3 GB").unwrap(), 3_000_000_000);
        for bad in ["", "MiB", "12 parsecs", "0", "-1G", "1e999"] {
            assert!(parse_bytes(bad).is_err(), "{bad:?} accepted");
        }
    }

    fn limits() -> DeviceLimits {
        DeviceLimits {
            device: "test device".into(),
            heap_bytes: 1 << 20,
            budget_bytes: None,
            max_image_dimension_3d: 64,
            max_storage_buffer_range: 4096,
            max_uniform_buffer_range: 256,
            max_allocation_bytes: 1 << 16,
        }
    }

    #[test]
    fn each_limit_is_named_where_a_resource_passes_it() {
        let l = limits();
        let image = |d| exceeded(ResourceKind::StorageImage, Extent::Image(d), 0, &l);
        assert_eq!(image([8, 8, 8]), None);
        assert_eq!(
            image([8, 65, 8]).as_deref(),
            Some("65 texels along y, beyond maxImageDimension3D = 64")
        );
        let storage = |b| exceeded(ResourceKind::StorageBuffer, Extent::Buffer(b), b, &l);
        assert_eq!(storage(4096), None);
        assert!(storage(4100)
            .unwrap()
            .contains("maxStorageBufferRange = 4.000 KiB"));
        let uniform = exceeded(ResourceKind::UniformBuffer, Extent::Buffer(300), 300, &l);
        assert!(uniform.unwrap().contains("maxUniformBufferRange"));
        // Within the dimensions, but padded past one allocation.
        let padded = exceeded(
            ResourceKind::StorageImage,
            Extent::Image([64, 64, 2]),
            1 << 17,
            &l,
        );
        assert!(padded
            .unwrap()
            .contains("maxMemoryAllocationSize = 64.000 KiB"));
    }

    fn resource(name: &'static str, device_bytes: u64) -> PlannedResource {
        PlannedResource {
            name,
            label: name,
            kind: ResourceKind::StorageImage,
            extent: Extent::Image([1, 1, 1]),
            bytes: device_bytes,
            device_bytes,
            used: true,
            exceeds: None,
        }
    }

    #[test]
    fn the_total_is_held_to_the_heap_or_the_smaller_budget() {
        let mut plan = MemoryPlan {
            split: None,
            resources: vec![resource("a", 300 << 10), resource("b", 700 << 10)],
            limits: limits(),
        };
        assert_eq!(plan.total_bytes(), 1000 << 10);
        assert!(plan.fits());
        plan.limits.budget_bytes = Some(999 << 10);
        let e = plan.check().unwrap_err().to_string();
        assert!(e.contains("beyond --max-device-memory 999.000 KiB"), "{e}");
        assert!(
            e.contains("the largest resources: the b 700.000 KiB, the a 300.000 KiB"),
            "{e}"
        );
        // A budget above the heap does not raise it.
        plan.limits.budget_bytes = Some(1 << 30);
        plan.resources.push(resource("c", 100 << 10));
        let e = plan.check().unwrap_err().to_string();
        assert!(
            e.contains("the device's largest heap (test device, 1.000 MiB)"),
            "{e}"
        );
        // A resource past a limit is named before the total.
        plan.resources[0].exceeds = Some("too wide".into());
        let e = plan.check().unwrap_err().to_string();
        assert!(
            e.starts_with("the a (a, image 1 x 1 x 1) does not fit"),
            "{e}"
        );
        assert!(plan.to_markdown().contains("Fits: no."));
    }

    #[test]
    fn bytes_read_in_binary_units() {
        assert_eq!(human_bytes(1000), "1000 B");
        assert_eq!(human_bytes(3 << 20), "3.000 MiB");
        assert_eq!(human_bytes(1536 << 20), "1.500 GiB");
    }
}

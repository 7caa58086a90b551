//! OpenEXR stacks: one single-channel f32 image with the slices stacked
//! vertically, the format compositors open. The shape of a stack is
//! [`StackShape`]; the geometry lives in the JSON sidecar (see [`crate::io`]).

use super::tiff::{check_len, StackShape};
use anyhow::{anyhow, bail, ensure, Context as _, Result};
use std::path::Path;

/// One single-channel ("Y") f32 OpenEXR image of `width x (height depth)`.
pub fn write_exr(path: &Path, shape: StackShape, data: &[f32]) -> Result<()> {
    use exr::prelude::*;
    check_len(shape, data)?;
    let size = (shape[0] as usize, shape[1] as usize * shape[2] as usize);
    let mut list = SmallVec::new();
    list.push(AnyChannel::new("Y", FlatSamples::F32(data.to_vec())));
    let channels = AnyChannels::sort(list);
    let layer = Layer::new(
        size,
        LayerAttributes::named("vkem"),
        Encoding::FAST_LOSSLESS,
        channels,
    );
    Image::from_layer(layer)
        .write()
        .to_file(path)
        .with_context(|| format!("OpenEXR encoding of {} failed", path.display()))
}

/// Reads a single-channel f32 OpenEXR image holding a stack of `shape`.
pub fn read_exr(path: &Path, shape: StackShape) -> Result<Vec<f32>> {
    use exr::prelude::*;
    let want = (shape[0] as usize, shape[1] as usize * shape[2] as usize);
    // Check the header before any pixel is decoded, so that a file claiming
    // a huge image is refused instead of allocated.
    let meta = exr::meta::MetaData::read_from_file(path, false)
        .map_err(|e| anyhow!("{}: not a readable OpenEXR file: {e}", path.display()))?;
    for header in &meta.headers {
        let size = (header.layer_size.0, header.layer_size.1);
        ensure!(
            size == want && header.channels.list.len() <= 4,
            "{}: the image is {} x {} with {} channels, the sidecar's shape needs {} x {} with one",
            path.display(),
            size.0,
            size.1,
            header.channels.list.len(),
            want.0,
            want.1
        );
    }
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| anyhow!("{}: not a readable OpenEXR file: {e}", path.display()))?;
    let layer = image.layer_data;
    let got = (layer.size.0, layer.size.1);
    ensure!(
        got == want,
        "{}: image is {} x {}, the sidecar's shape needs {} x {}",
        path.display(),
        got.0,
        got.1,
        want.0,
        want.1
    );
    let channel = layer
        .channel_data
        .list
        .iter()
        .find(|c| c.name.eq("Y"))
        .or(layer.channel_data.list.first())
        .ok_or_else(|| anyhow!("{}: no channel", path.display()))?;
    match &channel.sample_data {
        FlatSamples::F32(v) => Ok(v.clone()),
        _ => bail!(
            "{}: channel {} is not 32-bit float; vkem reads f32 OpenEXR only",
            path.display(),
            channel.name
        ),
    }
}

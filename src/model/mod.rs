//! The problem's definitions, shared by the GPU engine and the CPU
//! reference, with no Vulkan in them: the lattices and their
//! nearest-neighbour function ([`lattice`], DESIGN section 2), the
//! parallel-beam geometry and the ray-sample placement ([`geometry`],
//! sections 1 and 3), the basis functions ([`kernel`], section 6), the
//! phantoms and their exact projections ([`phantom`], section 7) and
//! Poisson noise ([`simulate`]); the chord model, nearest neighbour without
//! a step ([`chord`], section 11), and the per-angle table both read
//! ([`angles`]); per-view geometry as ASTRA's vectors ([`vectors`]).

pub mod angles;
pub mod attenuation;
pub mod axis;
pub mod blobs;
pub mod chord;
pub mod collimator;
pub mod geometry;
pub mod kernel;
pub mod lattice;
pub mod marschner_lobb;
pub mod objects;
pub mod phantom;
pub mod post_filter;
pub mod prior;
pub mod psf;
pub mod simulate;
pub mod vectors;

/// The rows of a text file of numbers, one record per line: `count`
/// finite numbers separated by spaces, tabs or commas, `#` starting a
/// comment, blank lines skipped. Returns each row with its 1-based line
/// number; errors name `name:line`, and `what` says what a row holds.
/// Phantom files and per-view geometry files share it.
pub(crate) fn number_rows(
    text: &str,
    name: &str,
    count: usize,
    what: &str,
) -> anyhow::Result<Vec<(usize, Vec<f64>)>> {
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let content = line.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let fields: Vec<&str> = content
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        let at = i + 1;
        anyhow::ensure!(
            fields.len() == count,
            "{name}:{at}: expected {count} numbers ({what}), found {}",
            fields.len()
        );
        let values = fields
            .iter()
            .enumerate()
            .map(|(k, f)| {
                f.parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        anyhow::anyhow!(
                            "{name}:{at}: column {}: {f:?} is not a finite number",
                            k + 1
                        )
                    })
            })
            .collect::<anyhow::Result<Vec<f64>>>()?;
        rows.push((at, values));
    }
    Ok(rows)
}

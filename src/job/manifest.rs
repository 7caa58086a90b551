//! A batch's scans: a manifest (JSON) or a list of inputs, each scan's
//! options deserialised into a [`Request`] when the batch starts, so that
//! a misspelt option or a value of the wrong type stops the batch before
//! any work, naming the scan and the option.

use super::Request;
use crate::batch::{expand, Scan};
use anyhow::{anyhow, bail, ensure, Context as _, Result};
use serde_json::{Map, Value};
use std::path::{Path, PathBuf};

/// The scans of a manifest (JSON):
///
/// ```json
/// { "options": { "lattice": "bcc", "iterations": 20 },
///   "scans": [ { "input": "scan01", "output": "out/scan01",
///                "options": { "iterations": 30 } } ] }
/// ```
///
/// or, instead of `"scans"`, `"inputs"`: a list of inputs or file-name
/// patterns (`*` and `?` in the last component, e.g. `"data/*.json"`)
/// with `"out_dir"`, where each output is named after its input. A scan's
/// options are the shared ones with its own replacing those it names
/// ([`Request::from_options`] reads them). The input, output and
/// `out_dir` are relative to the manifest's folder; paths inside the
/// options (`truth`, an `initial` volume) to the working directory, as on
/// the command line.
pub fn read_manifest(path: &Path) -> Result<Vec<Scan>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the manifest {}", path.display()))?;
    let root: Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not valid JSON", path.display()))?;
    let base = path.parent().unwrap_or(Path::new(""));
    let name = path.display().to_string();
    let root = root
        .as_object()
        .ok_or_else(|| anyhow!("{name}: the manifest must be a JSON object"))?;
    for key in root.keys() {
        ensure!(
            ["options", "scans", "inputs", "out_dir"].contains(&key.as_str()),
            "{name}: unknown field {key:?} (expected options, scans, or inputs with out_dir)"
        );
    }
    let shared = match root.get("options") {
        Some(Value::Object(o)) => o.clone(),
        Some(other) => bail!("{name}: \"options\" must be an object, not {other}"),
        None => Map::new(),
    };
    let resolve = |p: &str| -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            base.join(p)
        }
    };
    match (root.get("scans"), root.get("inputs")) {
        (Some(Value::Array(list)), None) => {
            let mut scans = Vec::new();
            for (i, item) in list.iter().enumerate() {
                let what = format!("{name}: scan {i}");
                let o = item
                    .as_object()
                    .ok_or_else(|| anyhow!("{what}: must be an object"))?;
                for key in o.keys() {
                    ensure!(
                        ["input", "output", "options"].contains(&key.as_str()),
                        "{what}: unknown field {key:?} (expected input, output, options)"
                    );
                }
                let field = |k: &str| -> Result<&str> {
                    o.get(k)
                        .and_then(Value::as_str)
                        .ok_or_else(|| anyhow!("{what}: field {k:?} must be a path (a string)"))
                };
                // Its own options replace the shared ones they name (with
                // `_` or `-`, the same option).
                let mut options: Map<String, Value> = Map::new();
                let own = match o.get("options") {
                    Some(Value::Object(own)) => own.clone(),
                    Some(other) => bail!("{what}: \"options\" must be an object, not {other}"),
                    None => Map::new(),
                };
                for (key, value) in shared.iter().chain(&own) {
                    options.insert(key.replace('_', "-"), value.clone());
                }
                let request = Request::from_options(&options, &what)?;
                scans.push(Scan {
                    index: i,
                    input: resolve(field("input")?),
                    output: resolve(field("output")?),
                    options: request.options(),
                });
            }
            check_outputs(&scans)?;
            Ok(scans)
        }
        (None, Some(Value::Array(list))) => {
            let out_dir = root
                .get("out_dir")
                .and_then(Value::as_str)
                .ok_or_else(|| anyhow!("{name}: \"inputs\" needs \"out_dir\" (a path)"))?;
            let mut inputs = Vec::new();
            for item in list {
                let p = item
                    .as_str()
                    .ok_or_else(|| anyhow!("{name}: \"inputs\" must hold paths (strings)"))?;
                inputs.extend(expand(&resolve(p))?);
            }
            let request = Request::from_options(&shared, &format!("{name}: \"options\""))?;
            scans_of_inputs(&inputs, &resolve(out_dir), &request)
        }
        (None, None) => bail!("{name}: no \"scans\" and no \"inputs\""),
        (Some(_), Some(_)) => bail!("{name}: give \"scans\" or \"inputs\", not both"),
        _ => bail!("{name}: \"scans\" and \"inputs\" must be lists"),
    }
}

/// Scans of projection files given as a list, each written to `out_dir`
/// under its input's name, all with `request`'s options.
pub fn scans_of_inputs(inputs: &[PathBuf], out_dir: &Path, request: &Request) -> Result<Vec<Scan>> {
    let options = request.options();
    let scans: Vec<Scan> = inputs
        .iter()
        .enumerate()
        .map(|(index, input)| {
            // The name without a data or sidecar extension (`run-0.5`
            // keeps its dot).
            let named = crate::io::sibling(input, "");
            let stem = named
                .file_name()
                .ok_or_else(|| anyhow!("{}: not a file name", input.display()))?;
            Ok(Scan {
                index,
                input: input.clone(),
                output: out_dir.join(stem),
                options: options.clone(),
            })
        })
        .collect::<Result<_>>()?;
    check_outputs(&scans)?;
    Ok(scans)
}

/// The request of a scan: its options, its input and its output.
pub fn scan_request(scan: &Scan) -> Result<Request> {
    let mut request = Request::from_options(&scan.options, &format!("scan {}", scan.index))?;
    request.projections = scan.input.clone();
    request.output = scan.output.clone();
    Ok(request)
}

/// Two scans writing one output would overwrite each other's work.
fn check_outputs(scans: &[Scan]) -> Result<()> {
    let mut seen = std::collections::HashMap::new();
    for s in scans {
        if let Some(first) = seen.insert(s.output.clone(), s.index) {
            bail!(
                "scans {first} and {} both write {}",
                s.index,
                s.output.display()
            );
        }
    }
    ensure!(!scans.is_empty(), "the batch has no scans");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn object(text: &str) -> Map<String, Value> {
        serde_json::from_str(text).unwrap()
    }

    #[test]
    fn options_deserialise_into_the_request_with_the_command_lines_defaults() {
        let r = Request::from_options(
            &object(
                r#"{"lattice": "bcc", "iterations": 7, "no_skip_zero": true,
                    "bcc-fewer": false, "shape": [8, 16, 16], "pixel_size": 0.5,
                    "angles": 90, "center-offset": ["auto", 0.25], "initial": 0.5,
                    "export": "nii,mha"}"#,
            ),
            "m",
        )
        .unwrap();
        assert_eq!(r.lattice.lattice, "bcc");
        assert_eq!(r.iterations, 7);
        assert!(r.no_skip_zero && !r.lattice.bcc_fewer);
        assert_eq!(r.lattice.shape, Some(vec![8, 16, 16]));
        assert_eq!(r.geometry.pixel_size, Some(vec![0.5]));
        assert_eq!(r.geometry.angles.as_deref(), Some("90"));
        assert_eq!(r.geometry.center_offset.as_deref(), Some("auto,0.25"));
        assert_eq!(r.initial, "0.5");
        assert_eq!(r.export, ["nii", "mha"]);
        // What is not named takes the command line's default.
        let line = Request::from_words("x".into(), "y".into(), &[]).unwrap();
        let empty = Request::from_options(&Map::new(), "m").unwrap();
        assert_eq!(empty.options(), line.options());
        assert_eq!(empty.subsets, 1);
        assert_eq!(empty.forward, "nn");
        // A list of one angle stays a list, not a count.
        let one = Request::from_options(&object(r#"{"angles": [5]}"#), "m").unwrap();
        assert_eq!(one.geometry.angles.as_deref(), Some("5,"));
        // The options object gives the request back, and the command
        // line's words give the same options as the object.
        assert_eq!(
            Request::from_options(&r.options(), "m").unwrap().options(),
            r.options()
        );
        let words: Vec<String> = "--lattice bcc --iterations 7 --no-skip-zero --shape 8,16,16 \
             --pixel-size 0.5 --angles 90 --center-offset auto,0.25 --initial 0.5 \
             --export nii,mha"
            .split(' ')
            .map(str::to_owned)
            .collect();
        let parsed = Request::from_words("x".into(), "y".into(), &words).unwrap();
        assert_eq!(parsed.options(), r.options());
    }

    #[test]
    fn a_bad_option_is_an_error_naming_it() {
        let e = |text: &str| {
            Request::from_options(&object(text), "m: scan 3")
                .unwrap_err()
                .to_string()
        };
        let t = e(r#"{"iteratons": 5}"#);
        assert!(
            t.contains("scan 3") && t.contains("unknown option \"iteratons\""),
            "{t}"
        );
        assert!(
            t.contains("iterations"),
            "the known options are listed: {t}"
        );
        let t = e(r#"{"output": "x"}"#);
        assert!(
            t.contains("\"output\"") && t.contains("not an option here"),
            "{t}"
        );
        let t = e(r#"{"lattice": "bcc", "iterations": 2.5}"#);
        assert!(t.contains("option \"iterations\""), "{t}");
        let t = e(r#"{"iterations": {"a": 1}}"#);
        assert!(t.contains("option \"iterations\""), "{t}");
        let t = e(r#"{"shape": [8, "x", 8]}"#);
        assert!(t.contains("option \"shape\""), "{t}");
        let words = ["--log".to_string(), "l.csv".to_string()];
        let t = Request::from_words("x".into(), "y".into(), &words)
            .unwrap_err()
            .to_string();
        assert!(
            t.contains("--log") && t.contains("not an option here"),
            "{t}"
        );
    }

    #[test]
    fn a_manifest_gives_each_scan_the_shared_options_then_its_own() {
        let dir = std::env::temp_dir().join(format!("vkem-manifest-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("m.json");
        std::fs::write(
            &path,
            r#"{"options": {"iterations": 5, "lattice": "bcc"},
                "scans": [{"input": "a", "output": "out/a"},
                          {"input": "/abs/b", "output": "out/b", "options": {"iterations": 7}}]}"#,
        )
        .unwrap();
        let scans = read_manifest(&path).unwrap();
        assert_eq!(scans[0].input, dir.join("a"));
        assert_eq!(scans[1].input, PathBuf::from("/abs/b"));
        let b = scan_request(&scans[1]).unwrap();
        assert_eq!((b.iterations, b.lattice.lattice.as_str()), (7, "bcc"));
        assert_eq!(b.output, dir.join("out/b"));
        assert_eq!(scan_request(&scans[0]).unwrap().iterations, 5);
        std::fs::write(
            &path,
            r#"{"scans": [{"input": "a", "output": "o"}, {"input": "b", "output": "o"}]}"#,
        )
        .unwrap();
        let e = read_manifest(&path).unwrap_err().to_string();
        assert!(e.contains("both write"), "{e}");
        std::fs::write(&path, r#"{"scans": [], "extra": 1}"#).unwrap();
        let e = read_manifest(&path).unwrap_err().to_string();
        assert!(e.contains("\"extra\""), "{e}");
        std::fs::write(
            &path,
            r#"{"scans": [{"input": "a", "output": "o", "options": {"subset": 2}}]}"#,
        )
        .unwrap();
        let e = read_manifest(&path).unwrap_err().to_string();
        assert!(e.contains("scan 0") && e.contains("\"subset\""), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

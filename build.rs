//! Compiles every shader variant in `glsl/` to SPIR-V with shaderc (glslang),
//! reflects the bindings each one uses (spirq), and writes:
//! - `$OUT_DIR/glsl/bindings.glsl`: the binding numbers of the resource
//!   table (`src/engine/table.rs`), included by every shader;
//! - `$OUT_DIR/resources.rs`: the `Resource` enum of the same table;
//! - `$OUT_DIR/shaders.rs`: every variant with its SPIR-V, workgroup shape
//!   and reflected binding uses, and the table that says which variant runs
//!   which pass for which lattice, kernel, back-projector and model.
//!
//! A GLSL error fails the build with the file and line of the error; so
//! does a shader that binds a resource with another kind than its row's.

#[path = "src/engine/table.rs"]
#[allow(dead_code)]
mod table;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use table::{ResourceKind, RESOURCES};

/// One SPIR-V variant: a GLSL file with #defines (only where the code path
/// or the resources it binds really differ: lattice, kernel, the gather's
/// target, the prefilter's stage; per-run values are specialisation or push
/// constants), and the pass it runs for which problems.
struct Variant {
    name: String,
    file: &'static str,
    defines: Vec<String>,
    workgroup: [u32; 3],
    /// A `Pass` expression.
    pass: String,
    /// `LatticeKind` variant, or any lattice.
    lattice: Option<&'static str>,
    /// `Kernel` variants, or any kernel.
    kernels: Option<Vec<&'static str>>,
    /// `BackProjector` variant, or any back-projector.
    back: Option<&'static str>,
    /// `Model` variant (sampled or chord), or any model.
    model: Option<&'static str>,
}

/// Per lattice: (variant suffix, #define).
const LATTICES: [(&str, &str, &str); 2] =
    [("CC", "LATTICE_CC", "Cc"), ("BCC", "LATTICE_BCC", "Bcc")];

/// Forward kernels: (lattice, suffix, #defines, kernel), in the order
/// `Kernel::available` lists them.
const FORWARD: &[(&str, &str, &[&str], &str)] = &[
    ("Cc", "NN", &["KERNEL_NN"], "Nearest"),
    ("Cc", "TRILINEAR", &["KERNEL_TRILINEAR"], "Trilinear"),
    ("Cc", "CUBIC", &["KERNEL_CUBIC"], "CubicBspline"),
    (
        "Cc",
        "CUBIC_PREFILTERED",
        &["KERNEL_CUBIC", "FORWARD_FROM_COEFFICIENTS"],
        "CubicPrefiltered",
    ),
    ("Bcc", "NN", &["KERNEL_NN"], "Nearest"),
    ("Bcc", "LINEAR_BOX", &["KERNEL_LINEAR_BOX"], "LinearBox"),
    ("Bcc", "QUINTIC_BOX", &["KERNEL_QUINTIC_BOX"], "QuinticBox"),
    (
        "Bcc",
        "QUINTIC_BOX_PREFILTERED",
        &["KERNEL_QUINTIC_BOX", "FORWARD_FROM_COEFFICIENTS"],
        "QuinticBoxPrefiltered",
    ),
];

/// Matched gathers: (lattice, suffix, #define, kernels). A prefiltered
/// kernel gathers with its spline; the prefilter follows (recording.rs).
const GATHER: &[(&str, &str, &str, &[&str])] = &[
    ("Cc", "NN", "KERNEL_NN", &["Nearest"]),
    ("Cc", "TRILINEAR", "KERNEL_TRILINEAR", &["Trilinear"]),
    (
        "Cc",
        "CUBIC",
        "KERNEL_CUBIC",
        &["CubicBspline", "CubicPrefiltered"],
    ),
    ("Bcc", "NN", "KERNEL_NN", &["Nearest"]),
    ("Bcc", "LINEAR_BOX", "KERNEL_LINEAR_BOX", &["LinearBox"]),
    (
        "Bcc",
        "QUINTIC_BOX",
        "KERNEL_QUINTIC_BOX",
        &["QuinticBox", "QuinticBoxPrefiltered"],
    ),
];

/// Prefilter targets, as `PrefilterTarget` variants (their index is the
/// GLSL `PREFILTER_TARGET`).
const TARGETS: [&str; 3] = ["Coefficients", "Backprojection", "Sensitivity"];
/// Chebyshev step roles, as `ChebyshevStep` variants (index = GLSL `CHEBYSHEV_STEP`).
const STEPS: [&str; 5] = ["First", "Second", "Odd", "Even", "Last"];

fn lattice_define(lattice: &str) -> &'static str {
    LATTICES.iter().find(|l| l.2 == lattice).unwrap().1
}

fn lattice_suffix(lattice: &str) -> &'static str {
    LATTICES.iter().find(|l| l.2 == lattice).unwrap().0
}

fn upper_snake(name: &str) -> String {
    let mut s = String::new();
    for (i, c) in name.chars().enumerate() {
        if c.is_uppercase() && i > 0 {
            s.push('_');
        }
        s.push(c.to_ascii_uppercase());
    }
    s
}

fn variants() -> Vec<Variant> {
    let mut v = Vec::new();
    let strings = |d: &[&str]| d.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    for &(lattice, suffix, defines, kernel) in FORWARD {
        let mut d = vec![lattice_define(lattice).to_string()];
        d.extend(strings(defines));
        v.push(Variant {
            name: format!("FORWARD_{}_{suffix}", lattice_suffix(lattice)),
            file: "forward.comp",
            defines: d,
            workgroup: table::RAY_GROUP,
            pass: "Pass::Forward".into(),
            lattice: Some(lattice),
            kernels: Some(vec![kernel]),
            back: None,
            model: Some("Sampled"),
        });
    }
    for (pass, prefix, extra) in [
        ("Backproject", "BACKPROJECT", None),
        ("Sensitivity", "SENSITIVITY", Some("SENSITIVITY")),
    ] {
        for &(lattice, suffix, define, kernels) in GATHER {
            let mut d = vec![lattice_define(lattice).to_string(), define.to_string()];
            d.extend(extra.map(String::from));
            v.push(Variant {
                name: format!("{prefix}_{}_{suffix}", lattice_suffix(lattice)),
                file: "backproject.comp",
                defines: d,
                workgroup: table::LATTICE_GROUP,
                pass: format!("Pass::{pass}"),
                lattice: Some(lattice),
                kernels: Some(kernels.to_vec()),
                back: Some("Matched"),
                model: Some("Sampled"),
            });
        }
        for (suffix, define, lattice) in LATTICES {
            let mut d = vec![define.to_string()];
            d.extend(extra.map(String::from));
            v.push(Variant {
                name: format!("{prefix}_VOXEL_{suffix}"),
                file: "backproject_voxel.comp",
                defines: d,
                workgroup: table::LATTICE_GROUP,
                pass: format!("Pass::{pass}"),
                lattice: Some(lattice),
                kernels: None,
                back: Some("VoxelDriven"),
                model: None,
            });
        }
    }
    // The CC nearest-neighbour forward projection in column form, for any
    // back-projector.
    v.push(Variant {
        name: "FORWARD_COLUMNS_CC_NN".into(),
        file: "forward_columns.comp",
        defines: vec!["LATTICE_CC".into(), "KERNEL_NN".into()],
        workgroup: table::RAY_GROUP,
        pass: "Pass::ForwardColumns".into(),
        lattice: Some("Cc"),
        kernels: Some(vec!["Nearest"]),
        back: None,
        model: Some("Sampled"),
    });
    // Nearest neighbour by lattice column (matched pairs only): on CC the
    // gather in two passes (rows binned into slices, then one invocation
    // per column and block of slices), on BCC in one. With SENSITIVITY the
    // same passes over ones give s = A^T 1.
    for (name, file, pass, lattice, workgroup, sensitivity) in [
        (
            "BIN_ROWS_CC_NN",
            "bin_rows.comp",
            "BinRows",
            "Cc",
            table::RAY_GROUP,
            false,
        ),
        (
            "GATHER_BINNED_CC_NN",
            "gather_binned.comp",
            "GatherBinned",
            "Cc",
            table::LATTICE_GROUP,
            false,
        ),
        (
            "BIN_ONES_CC_NN",
            "bin_rows.comp",
            "BinOnes",
            "Cc",
            table::RAY_GROUP,
            true,
        ),
        (
            "GATHER_BINNED_SENSITIVITY_CC_NN",
            "gather_binned.comp",
            "GatherBinnedSensitivity",
            "Cc",
            table::LATTICE_GROUP,
            true,
        ),
        (
            "GATHER_COLUMNS_BCC_NN",
            "gather_columns_bcc.comp",
            "GatherColumns",
            "Bcc",
            table::LATTICE_GROUP,
            false,
        ),
        (
            "GATHER_COLUMNS_SENSITIVITY_BCC_NN",
            "gather_columns_bcc.comp",
            "GatherColumnsSensitivity",
            "Bcc",
            table::LATTICE_GROUP,
            true,
        ),
    ] {
        let mut defines = vec![lattice_define(lattice).to_string(), "KERNEL_NN".to_string()];
        if sensitivity {
            defines.push("SENSITIVITY".into());
        }
        // Rows binned into slices are the same for both models.
        let model = if file == "bin_rows.comp" {
            None
        } else {
            Some("Sampled")
        };
        v.push(Variant {
            name: name.into(),
            file,
            defines,
            workgroup,
            pass: format!("Pass::{pass}"),
            lattice: Some(lattice),
            kernels: Some(vec!["Nearest"]),
            back: Some("Matched"),
            model,
        });
    }
    // The chord model (nearest neighbour without a step): per ray and per
    // point on both lattices, and CC's column forms.
    let mut chord = |name: String, file, pass: &str, lattice, workgroup, extra: Option<&str>| {
        let mut defines = vec![
            lattice_define(lattice).to_string(),
            "KERNEL_NN".to_string(),
            "MODEL_CHORD".to_string(),
        ];
        defines.extend(extra.map(String::from));
        v.push(Variant {
            name,
            file,
            defines,
            workgroup,
            pass: format!("Pass::{pass}"),
            lattice: Some(lattice),
            kernels: Some(vec!["Nearest"]),
            back: (pass != "Forward" && pass != "ForwardColumns").then_some("Matched"),
            model: Some("Chord"),
        });
    };
    for (suffix, _, lattice) in LATTICES {
        chord(
            format!("FORWARD_{suffix}_CHORD"),
            "forward.comp",
            "Forward",
            lattice,
            table::RAY_GROUP,
            None,
        );
        for (pass, prefix, extra) in [
            ("Backproject", "BACKPROJECT", None),
            ("Sensitivity", "SENSITIVITY", Some("SENSITIVITY")),
        ] {
            chord(
                format!("{prefix}_{suffix}_CHORD"),
                "backproject.comp",
                pass,
                lattice,
                table::LATTICE_GROUP,
                extra,
            );
        }
    }
    chord(
        "FORWARD_COLUMNS_CC_CHORD".into(),
        "forward_columns.comp",
        "ForwardColumns",
        "Cc",
        table::RAY_GROUP,
        None,
    );
    for (name, file, pass, lattice, extra) in [
        (
            "GATHER_BINNED_CC_CHORD",
            "gather_binned.comp",
            "GatherBinned",
            "Cc",
            None,
        ),
        (
            "GATHER_BINNED_SENSITIVITY_CC_CHORD",
            "gather_binned.comp",
            "GatherBinnedSensitivity",
            "Cc",
            Some("SENSITIVITY"),
        ),
        (
            "GATHER_COLUMNS_BCC_CHORD",
            "gather_columns_bcc.comp",
            "GatherColumns",
            "Bcc",
            None,
        ),
        (
            "GATHER_COLUMNS_SENSITIVITY_BCC_CHORD",
            "gather_columns_bcc.comp",
            "GatherColumnsSensitivity",
            "Bcc",
            Some("SENSITIVITY"),
        ),
    ] {
        chord(
            name.into(),
            file,
            pass,
            lattice,
            table::LATTICE_GROUP,
            extra,
        );
    }
    // Opposite angles of the chord model: the partners' projections
    // mirrored from the firsts', the partners' corrections folded into
    // the firsts'.
    for (name, file, pass) in [
        ("MIRROR_MODEL", "mirror_model.comp", "MirrorModel"),
        ("FOLD_RATIOS", "fold_ratios.comp", "FoldRatios"),
    ] {
        v.push(Variant {
            name: name.into(),
            file,
            defines: vec![],
            workgroup: table::RAY_GROUP,
            pass: format!("Pass::{pass}"),
            lattice: None,
            kernels: Some(vec!["Nearest"]),
            back: Some("Matched"),
            model: Some("Chord"),
        });
    }
    for (name, file, pass, workgroup) in [
        (
            "CORRECTION",
            "correction.comp",
            "Correction",
            table::CORRECTION_GROUP,
        ),
        ("UPDATE", "update.comp", "Update", table::LATTICE_GROUP),
        ("METRICS", "metrics.comp", "Metrics", table::LATTICE_GROUP),
        (
            "PROJECTION_TOTAL",
            "projection_total.comp",
            "ProjectionTotal",
            table::LATTICE_GROUP,
        ),
    ] {
        v.push(Variant {
            name: name.into(),
            file,
            defines: vec![],
            workgroup,
            pass: format!("Pass::{pass}"),
            lattice: None,
            kernels: None,
            back: None,
            model: None,
        });
    }
    for (t, target) in TARGETS.iter().enumerate() {
        for axis in 0..3 {
            v.push(Variant {
                name: format!(
                    "PREFILTER_{}_{}",
                    upper_snake(target),
                    ["X", "Y", "Z"][axis]
                ),
                file: "prefilter.comp",
                defines: vec![
                    format!("PREFILTER_TARGET={t}"),
                    format!("PREFILTER_AXIS={axis}"),
                ],
                workgroup: table::LINE_GROUP,
                pass: format!("Pass::Prefilter(PrefilterTarget::{target}, {axis})"),
                lattice: Some("Cc"),
                kernels: Some(vec!["CubicPrefiltered"]),
                back: None,
                model: None,
            });
        }
        for (s, step) in STEPS.iter().enumerate() {
            v.push(Variant {
                name: format!("CHEBYSHEV_{}_{}", upper_snake(target), upper_snake(step)),
                file: "prefilter_bcc.comp",
                defines: vec![
                    format!("PREFILTER_TARGET={t}"),
                    format!("CHEBYSHEV_STEP={s}"),
                ],
                workgroup: table::LATTICE_GROUP,
                pass: format!("Pass::Chebyshev(PrefilterTarget::{target}, ChebyshevStep::{step})"),
                lattice: Some("Bcc"),
                kernels: Some(vec!["QuinticBoxPrefiltered"]),
                back: None,
                model: None,
            });
        }
    }
    v
}

/// The generated `bindings.glsl`.
fn bindings_glsl() -> String {
    let mut s = String::from(
        "// Generated by build.rs from src/engine/table.rs (RESOURCES): do not edit.\n\
         // The one descriptor set every pass uses; a pass declares what it touches.\n\
         #ifndef VKEM_BINDINGS_GLSL\n#define VKEM_BINDINGS_GLSL\n\n",
    );
    for (i, r) in RESOURCES.iter().enumerate() {
        writeln!(s, "#define BINDING_{} {i}", upper_snake(r.name)).unwrap();
    }
    writeln!(
        s,
        "\n#define COUNTERS_PER_SLOT {}\n#define SLICE_BLOCK {}\n#define ROW_BLOCK {}\n\n\
         // The workgroup shape of this variant (table.rs), #defined by build.rs.\n\
         layout(local_size_x = WORKGROUP_X, local_size_y = WORKGROUP_Y, local_size_z = WORKGROUP_Z) in;\n\
         #define WORKGROUP_INVOCATIONS (WORKGROUP_X * WORKGROUP_Y * WORKGROUP_Z)\n\n\
         #include \"pass_constants.glsl\"\n\n#endif",
        table::COUNTERS_PER_SLOT,
        table::SLICE_BLOCK,
        table::ROW_BLOCK
    )
    .unwrap();
    s
}

/// The generated `Resource` enum.
fn resources_rs() -> String {
    let mut s = String::from(
        "/// The engine's GPU resources, one per row of [`super::table::RESOURCES`]\n\
         /// (generated by build.rs; the binding is the row's index).\n\
         #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]\npub enum Resource {\n",
    );
    for r in RESOURCES {
        writeln!(s, "    /// {}\n    {},", r.doc, r.name).unwrap();
    }
    s.push_str("}\n\nimpl Resource {\n    /// Every resource, in binding order.\n");
    writeln!(s, "    pub const ALL: [Resource; {}] = [", RESOURCES.len()).unwrap();
    for r in RESOURCES {
        writeln!(s, "        Resource::{},", r.name).unwrap();
    }
    s.push_str("    ];\n}\n");
    s
}

/// The kernels of each lattice (`Kernel::available`): those with a forward
/// variant, in the table's order.
fn kernels_rs() -> String {
    let mut s = String::from("// Generated by build.rs from its FORWARD table.\n");
    for (_, _, lattice) in LATTICES {
        let list: Vec<String> = FORWARD
            .iter()
            .filter(|f| f.0 == lattice)
            .map(|f| format!("Kernel::{}", f.3))
            .collect();
        writeln!(
            s,
            "/// The kernels on {lattice}, in build.rs's table order.\nconst {}_KERNELS: &[Kernel] = &[{}];",
            lattice.to_uppercase(),
            list.join(", ")
        )
        .unwrap();
    }
    s
}

/// (binding, read, written) of every descriptor the variant's entry point uses.
fn reflect(name: &str, spirv: &[u32]) -> Vec<(usize, bool, bool)> {
    use spirq::ty::{AccessType, DescriptorType};
    let entries = spirq::ReflectConfig::new()
        .spv(spirv)
        .ref_all_rscs(false)
        .reflect()
        .unwrap_or_else(|e| panic!("shader variant {name}: SPIR-V reflection failed: {e}"));
    assert_eq!(entries.len(), 1, "shader variant {name}: one entry point");
    let mut uses = Vec::new();
    for var in &entries[0].vars {
        let spirq::var::Variable::Descriptor {
            desc_bind, desc_ty, ..
        } = var
        else {
            continue;
        };
        let binding = desc_bind.bind() as usize;
        assert!(
            desc_bind.set() == 0 && binding < RESOURCES.len(),
            "shader variant {name}: set {} binding {binding} is not in the resource table",
            desc_bind.set()
        );
        let row = &RESOURCES[binding];
        let (kind, access) = match desc_ty {
            DescriptorType::UniformBuffer() => (ResourceKind::UniformBuffer, AccessType::ReadOnly),
            DescriptorType::StorageBuffer(a) => (ResourceKind::StorageBuffer, *a),
            DescriptorType::StorageImage(a) => (ResourceKind::StorageImage, *a),
            other => panic!("shader variant {name}: binding {binding} is a {other:?}"),
        };
        assert!(
            kind == row.kind,
            "shader variant {name}: binding {binding} ({}) is bound as {kind:?}, the table says {:?}",
            row.name,
            row.kind
        );
        let read = matches!(access, AccessType::ReadOnly | AccessType::ReadWrite);
        let written = matches!(access, AccessType::WriteOnly | AccessType::ReadWrite);
        uses.push((binding, read, written));
    }
    uses.sort();
    uses
}

fn main() {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let glsl = root.join("glsl");
    let include_dir = glsl.join("include");
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    println!("cargo:rerun-if-changed=glsl");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=src/engine/table.rs");
    for entry in std::fs::read_dir(&include_dir).unwrap() {
        println!("cargo:rerun-if-changed={}", entry.unwrap().path().display());
    }

    let generated_include = out.join("glsl");
    std::fs::create_dir_all(&generated_include).unwrap();
    std::fs::write(generated_include.join("bindings.glsl"), bindings_glsl()).unwrap();
    std::fs::write(out.join("resources.rs"), resources_rs()).unwrap();
    std::fs::write(out.join("kernels.rs"), kernels_rs()).unwrap();

    let compiler = shaderc::Compiler::new().expect("shaderc: cannot create a compiler");
    let mut table = String::from("// Generated by build.rs from its variant table.\n\n");
    let mut all =
        String::from("/// Every compiled variant.\npub const ALL: &[ShaderVariant] = &[\n");
    let mut passes = String::from(
        "/// Which variant runs which pass, for which problems (generated from\n\
         /// build.rs's variant table).\npub const PASS_VARIANTS: &[PassVariant] = &[\n",
    );
    for v in variants() {
        let path = glsl.join(v.file);
        let source = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
        let mut options = shaderc::CompileOptions::new().expect("shaderc: cannot create options");
        options.set_target_env(
            shaderc::TargetEnv::Vulkan,
            shaderc::EnvVersion::Vulkan1_1 as u32,
        );
        options.set_optimization_level(shaderc::OptimizationLevel::Performance);
        options.set_warnings_as_errors();
        for (axis, n) in ["X", "Y", "Z"].iter().zip(v.workgroup) {
            options.add_macro_definition(&format!("WORKGROUP_{axis}"), Some(&format!("{n}u")));
        }
        for d in &v.defines {
            let (key, value) = d.split_once('=').unwrap_or((d, "1"));
            options.add_macro_definition(key, Some(value));
        }
        let dirs = [generated_include.clone(), include_dir.clone()];
        options.set_include_callback(move |requested, _kind, _from, _depth| {
            let p = dirs
                .iter()
                .map(|d| d.join(requested))
                .find(|p| p.exists())
                .ok_or_else(|| format!("cannot include {requested}: not in {dirs:?}"))?;
            std::fs::read_to_string(&p)
                .map(|content| shaderc::ResolvedInclude {
                    resolved_name: p.display().to_string(),
                    content,
                })
                .map_err(|e| format!("cannot include {}: {e}", p.display()))
        });
        let artifact = compiler
            .compile_into_spirv(
                &source,
                shaderc::ShaderKind::Compute,
                &path.display().to_string(),
                "main",
                Some(&options),
            )
            .unwrap_or_else(|e| {
                panic!(
                    "shader variant {} ({}, {:?}):\n{e}",
                    v.name, v.file, v.defines
                )
            });
        let uses = reflect(&v.name, artifact.as_binary());
        let spv = out.join(format!("{}.spv", v.name.to_lowercase()));
        std::fs::write(&spv, artifact.as_binary_u8()).expect("cannot write SPIR-V");
        write_variant(&mut table, &v, &uses, &spv);
        writeln!(all, "    {},", v.name).unwrap();
        let opt = |o: Option<String>| o.map_or("None".to_string(), |s| format!("Some({s})"));
        writeln!(
            passes,
            "    PassVariant {{\n        pass: {},\n        lattice: {},\n        kernels: {},\n        \
             back: {},\n        model: {},\n        variant: {},\n    }},",
            v.pass,
            opt(v.lattice.map(|l| format!("LatticeKind::{l}"))),
            opt(v.kernels.as_ref().map(|k| {
                let list: Vec<String> = k.iter().map(|k| format!("Kernel::{k}")).collect();
                format!("&[{}]", list.join(", "))
            })),
            opt(v.back.map(|b| format!("BackProjector::{b}"))),
            opt(v.model.map(|m| format!("Model::{m}"))),
            v.name
        )
        .unwrap();
    }
    all.push_str("];\n\n");
    passes.push_str("];\n");
    table.push_str(&all);
    table.push_str(&passes);
    std::fs::write(out.join("shaders.rs"), table).expect("cannot write shaders.rs");
}

fn write_variant(table: &mut String, v: &Variant, uses: &[(usize, bool, bool)], spv: &Path) {
    let uses: Vec<String> = uses
        .iter()
        .map(|&(b, read, written)| {
            format!(
                "BindingUse {{ resource: Resource::{}, read: {read}, written: {written} }}",
                RESOURCES[b].name
            )
        })
        .collect();
    writeln!(
        table,
        "/// `glsl/{file}` with {defines:?}.\npub const {name}: ShaderVariant = ShaderVariant {{\n    \
         name: {name:?},\n    file: {file:?},\n    defines: &{defines:?},\n    \
         workgroup: {workgroup:?},\n    uses: &[{uses}],\n    \
         spirv: include_bytes!({spv:?}),\n}};\n",
        name = v.name,
        file = v.file,
        defines = v.defines,
        workgroup = v.workgroup,
        uses = uses.join(", "),
        spv = spv.display().to_string()
    )
    .unwrap();
}

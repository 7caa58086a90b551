//! Compiles every shader variant of the pass table (`src/engine/pass_table.rs`)
//! to SPIR-V with shaderc (glslang), reflects each one (spirq), checks it
//! against its row, and writes:
//! - `$OUT_DIR/glsl/bindings.glsl`: the binding numbers of the resource
//!   table (`src/engine/table.rs`), included by every shader;
//! - `$OUT_DIR/resources.rs`: the `Resource` enum of the same table;
//! - `$OUT_DIR/pass.rs`: the `Pass` enum, each pass's workgroup and
//!   dispatch rule;
//! - `$OUT_DIR/shaders.rs`: every variant with its SPIR-V, workgroup shape
//!   and reflected binding uses, and the table of which variant runs which
//!   pass for which lattice, kernel, back-projector and model;
//! - `$OUT_DIR/layouts.rs`: compile-time checks that the Rust structs
//!   mirroring GLSL blocks have the reflected offsets and sizes;
//! - `$OUT_DIR/kernels.rs`: the kernels of each lattice.
//!
//! The build fails, naming the variant, on a GLSL error, on a binding of
//! another kind than its resource row's, on an access the pass row does not
//! declare (or a declared one no variant has), on a write of host data and
//! on a workgroup shape other than the row's.

#[path = "src/engine/table.rs"]
#[allow(dead_code)]
mod table;

#[path = "src/engine/pass_table.rs"]
#[allow(dead_code)]
mod pass_table;

use pass_table::{Instances, Mirror, PassRow, DETECTOR_STEPS, MIRRORS, PASSES, STEPS, TARGETS};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use table::{ResourceKind, RESOURCES};

/// One SPIR-V variant: a row's file with one variant's (and instance's)
/// `#define`s.
struct Variant {
    name: String,
    row: &'static PassRow,
    spec: pass_table::VariantRow,
    /// A `Pass` expression.
    pass: String,
    defines: Vec<String>,
}

/// Lattice kinds: (`LatticeKind` variant, name suffix).
const LATTICES: [(&str, &str); 2] = [("Cc", "CC"), ("Bcc", "BCC")];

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

/// Every variant of every row: its variants times its instances.
fn variants() -> Vec<Variant> {
    let mut out = Vec::new();
    for row in PASSES {
        // (pass expression, name suffix, defines) of each instance.
        let instances_of = |lattice: Option<&str>| -> Vec<(String, String, Vec<String>)> {
            match row.instances {
                Instances::One => vec![(format!("Pass::{}", row.pass), String::new(), vec![])],
                Instances::PrefilterAxes(targets) => targets
                    .iter()
                    .flat_map(|target| {
                        let t = TARGETS.iter().position(|x| x == target).unwrap();
                        (0..3).map(move |axis| {
                            (
                                format!("Pass::Prefilter(PrefilterTarget::{target}, {axis})"),
                                format!("_{}_{}", upper_snake(target), ["X", "Y", "Z"][axis]),
                                vec![
                                    format!("PREFILTER_TARGET={t}"),
                                    format!("PREFILTER_AXIS={axis}"),
                                ],
                            )
                        })
                    })
                    .collect(),
                Instances::ChebyshevSteps(targets) => targets
                    .iter()
                    .flat_map(|target| {
                        let t = TARGETS.iter().position(|x| x == target).unwrap();
                        STEPS.iter().enumerate().map(move |(s, step)| {
                            (
                                format!(
                                "Pass::Chebyshev(PrefilterTarget::{target}, ChebyshevStep::{step})"
                            ),
                                format!("_{}_{}", upper_snake(target), upper_snake(step)),
                                vec![
                                    format!("PREFILTER_TARGET={t}"),
                                    format!("CHEBYSHEV_STEP={s}"),
                                ],
                            )
                        })
                    })
                    .collect(),
                Instances::DetectorSteps => DETECTOR_STEPS
                    .iter()
                    .enumerate()
                    .map(|(i, step)| {
                        (
                            format!("Pass::Detector(DetectorStep::{step})"),
                            format!("_{}", upper_snake(step)),
                            vec![format!("DETECTOR_STEP={i}")],
                        )
                    })
                    .collect(),
                Instances::PsfSteps(targets) => {
                    let steps =
                        pass_table::psf_steps(lattice.expect("a PSF variant names its lattice"));
                    targets
                        .iter()
                        .flat_map(|target| {
                            let t = TARGETS.iter().position(|x| x == target).unwrap();
                            (0..steps).map(move |step| {
                                (
                                    format!("Pass::Psf(PrefilterTarget::{target}, {step})"),
                                    format!("_{}_{step}", upper_snake(target)),
                                    vec![format!("PSF_TARGET={t}"), format!("PSF_STEP={step}")],
                                )
                            })
                        })
                        .collect()
                }
            }
        };
        for spec in row.variants {
            for (pass, suffix, instance_defines) in &instances_of(spec.lattice) {
                let mut name = row.name.to_string();
                if !spec.suffix.is_empty() {
                    name = format!("{name}_{}", spec.suffix);
                }
                name.push_str(suffix);
                let mut defines: Vec<String> = spec.defines.iter().map(|d| d.to_string()).collect();
                defines.extend(row.defines.iter().map(|d| d.to_string()));
                defines.extend(instance_defines.iter().cloned());
                out.push(Variant {
                    name,
                    row,
                    spec: *spec,
                    pass: pass.clone(),
                    defines,
                });
            }
        }
    }
    out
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
        "\n#define COUNTERS_PER_SLOT {}\n#define SLICE_BLOCK {}\n#define ROW_BLOCK {}\n#define HERE_CHUNK {}\n\n\
         // The workgroup shape of this variant (pass_table.rs), #defined by build.rs.\n\
         layout(local_size_x = WORKGROUP_X, local_size_y = WORKGROUP_Y, local_size_z = WORKGROUP_Z) in;\n\
         #define WORKGROUP_INVOCATIONS (WORKGROUP_X * WORKGROUP_Y * WORKGROUP_Z)\n\n\
         #include \"pass_constants.glsl\"\n\n#endif",
        table::COUNTERS_PER_SLOT,
        table::SLICE_BLOCK,
        table::ROW_BLOCK,
        table::HERE_CHUNK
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

/// The kernels of each lattice (`Kernel::available`): those of the forward
/// row's sampled variants, in the table's order.
fn kernels_rs() -> String {
    let forward = PASSES.iter().find(|r| r.pass == "Forward").unwrap();
    let mut s = String::from("// Generated by build.rs from the pass table's forward row.\n");
    for (lattice, _) in LATTICES {
        let list: Vec<String> = forward
            .variants
            .iter()
            .filter(|v| v.lattice == Some(lattice) && v.model == Some("Sampled"))
            .flat_map(|v| v.kernels.unwrap().iter().map(|k| format!("Kernel::{k}")))
            .collect();
        writeln!(
            s,
            "/// The kernels on {lattice}, in the pass table's order.\nconst {}_KERNELS: &[Kernel] = &[{}];",
            lattice.to_uppercase(),
            list.join(", ")
        )
        .unwrap();
    }
    s
}

/// The generated `Pass` enum and each pass's workgroup and dispatch rule
/// (every row of a pass must agree on both).
fn pass_rs() -> String {
    let mut names: Vec<&PassRow> = Vec::new();
    for row in PASSES {
        match names.iter().find(|r| r.pass == row.pass) {
            Some(first) => assert!(
                first.workgroup == row.workgroup && first.threads == row.threads,
                "pass table: the rows of {} differ in workgroup or threads",
                row.pass
            ),
            None => names.push(row),
        }
    }
    let mut s = String::from(
        "// Generated by build.rs from src/engine/pass_table.rs: do not edit.\n\n\
         /// The compute passes, one pipeline each (a row of the pass table).\n\
         #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]\npub enum Pass {\n",
    );
    let payload = |row: &PassRow| match row.instances {
        Instances::One => "",
        Instances::PrefilterAxes(_) => "(PrefilterTarget, u8)",
        Instances::ChebyshevSteps(_) => "(PrefilterTarget, ChebyshevStep)",
        Instances::PsfSteps(_) => "(PrefilterTarget, u8)",
        Instances::DetectorSteps => "(DetectorStep)",
    };
    let pattern = |row: &PassRow| match row.instances {
        Instances::One => format!("Pass::{}", row.pass),
        _ => format!("Pass::{}(..)", row.pass),
    };
    for row in &names {
        writeln!(s, "    /// {}\n    {}{},", row.doc, row.pass, payload(row)).unwrap();
    }
    s.push_str(
        "}\n\nimpl Pass {\n    /// The workgroup shape of its variants (their reflected `LocalSize`).\n    \
         pub fn workgroup(self) -> [u32; 3] {\n        match self {\n",
    );
    for row in &names {
        writeln!(s, "            {} => {:?},", pattern(row), row.workgroup).unwrap();
    }
    s.push_str(
        "        }\n    }\n\n    /// What one invocation covers, which sizes its dispatch.\n    \
         pub fn threads(self) -> Threads {\n        match self {\n",
    );
    for row in &names {
        writeln!(
            s,
            "            {} => Threads::{:?},",
            pattern(row),
            row.threads
        )
        .unwrap();
    }
    s.push_str("        }\n    }\n}\n");
    s
}

/// A mirrored block's (member name, offset) and size.
type Layout = (Vec<(String, usize)>, usize);

/// What reflection found in one variant.
struct Reflected {
    /// (binding, read, written) of every descriptor its entry point uses.
    uses: Vec<(usize, bool, bool)>,
    local_size: [u32; 3],
    /// Per mirrored block (its `MIRRORS` index): (member name, offset) and
    /// the size (a runtime array's stride for `Mirror::Elements`).
    layouts: BTreeMap<usize, Layout>,
}

fn struct_layout(name: &str, ty: &spirq::ty::Type) -> Layout {
    use spirq::ty::{SpirvType, Type};
    let Type::Struct(st) = ty else {
        panic!("shader variant {name}: a mirrored block is a {ty:?}, not a struct")
    };
    let members = st
        .members
        .iter()
        .map(|m| (m.name.clone().unwrap_or_default(), m.offset.unwrap_or(0)))
        .collect();
    (members, st.min_nbyte().unwrap_or(0))
}

fn reflect(name: &str, spirv: &[u32]) -> Reflected {
    use spirq::constant::ConstantValue;
    use spirq::ty::{AccessType, DescriptorType, Type};
    use spirq::var::Variable;
    let entries = spirq::ReflectConfig::new()
        .spv(spirv)
        .ref_all_rscs(false)
        .reflect()
        .unwrap_or_else(|e| panic!("shader variant {name}: SPIR-V reflection failed: {e}"));
    assert_eq!(entries.len(), 1, "shader variant {name}: one entry point");
    let entry = &entries[0];
    let mut uses = Vec::new();
    let mut layouts = BTreeMap::new();
    for var in &entry.vars {
        match var {
            Variable::Descriptor {
                desc_bind,
                desc_ty,
                ty,
                ..
            } => {
                let binding = desc_bind.bind() as usize;
                assert!(
                    desc_bind.set() == 0 && binding < RESOURCES.len(),
                    "shader variant {name}: set {} binding {binding} is not in the resource table",
                    desc_bind.set()
                );
                let row = &RESOURCES[binding];
                let (kind, access) = match desc_ty {
                    DescriptorType::UniformBuffer() => {
                        (ResourceKind::UniformBuffer, AccessType::ReadOnly)
                    }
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
                for (i, (_, mirror)) in MIRRORS.iter().enumerate() {
                    match *mirror {
                        Mirror::Block(r) if r == row.name => {
                            layouts.insert(i, struct_layout(name, ty));
                        }
                        Mirror::Elements(r) if r == row.name => {
                            let Type::Struct(st) = ty else {
                                panic!("shader variant {name}: {r} is not a block")
                            };
                            let stride = match st.members.as_slice() {
                                [m] => match &m.ty {
                                    Type::Array(a) if a.nelement.is_none() => a.stride,
                                    _ => None,
                                },
                                _ => None,
                            };
                            let stride = stride.unwrap_or_else(|| {
                                panic!("shader variant {name}: {r} is not one runtime array")
                            });
                            layouts.insert(i, (vec![], stride));
                        }
                        _ => {}
                    }
                }
            }
            Variable::PushConstant { ty, .. } => {
                for (i, (_, mirror)) in MIRRORS.iter().enumerate() {
                    if matches!(mirror, Mirror::PushConstants) {
                        layouts.insert(i, struct_layout(name, ty));
                    }
                }
            }
            _ => {}
        }
    }
    uses.sort();
    let mut local_size = None;
    for mode in &entry.exec_modes {
        if mode.exec_mode == spirq::spirv::ExecutionMode::LocalSize {
            let size: Vec<u32> = mode
                .operands
                .iter()
                .map(|c| match &c.value {
                    ConstantValue::U32(x) => *x,
                    ConstantValue::S32(x) => *x as u32,
                    ConstantValue::Typeless(b) if b.len() == 4 => {
                        u32::from_le_bytes([b[0], b[1], b[2], b[3]])
                    }
                    other => panic!("shader variant {name}: LocalSize operand {other:?}"),
                })
                .collect();
            local_size = Some([size[0], size[1], size[2]]);
        }
    }
    Reflected {
        uses,
        local_size: local_size
            .unwrap_or_else(|| panic!("shader variant {name}: no LocalSize execution mode")),
        layouts,
    }
}

/// The compile-time checks of the mirrored structs: every reflected member
/// at the offset of the Rust field of its name, and the same size; the
/// variants that see a block must agree on its layout.
fn layouts_rs(reflected: &[(&Variant, &Reflected)], named: &[Reflected]) -> String {
    let mut s = String::from(
        "// Generated by build.rs from the reflected SPIR-V: the Rust structs that\n\
         // mirror GLSL blocks (pass_table.rs, MIRRORS) have their offsets and sizes.\n",
    );
    for (i, (path, mirror)) in MIRRORS.iter().enumerate() {
        let mut seen: Option<(&str, &Layout)> = None;
        for (v, r) in reflected {
            if let Some(layout) = r.layouts.get(&i) {
                match seen {
                    Some((first, l)) => assert!(
                        l == layout,
                        "shader variants {first} and {} disagree on the layout mirrored by {path}",
                        v.name
                    ),
                    None => seen = Some((&v.name, layout)),
                }
            }
        }
        let (first, (members, size)) =
            seen.unwrap_or_else(|| panic!("no shader variant uses the block mirrored by {path}"));
        // The names from the unoptimised compile, the same offsets.
        let (names, named_size) = &named[i].layouts[&i];
        let offsets = |m: &[(String, usize)]| m.iter().map(|x| x.1).collect::<Vec<_>>();
        assert!(
            offsets(names) == offsets(members) && named_size == size,
            "the unoptimised {first} lays out the block of {path} otherwise"
        );
        let members = names;
        writeln!(s, "\n// {path} ({mirror:?}, as {first} sees it).").unwrap();
        for (member, offset) in members {
            assert!(
                !member.is_empty(),
                "{first}: a member of {path}'s block has no name"
            );
            writeln!(
                s,
                "const _: () = assert!(\n    std::mem::offset_of!({path}, {member}) == {offset},\n    \
                 \"{path}::{member} is not at the GLSL block's offset {offset}\"\n);"
            )
            .unwrap();
        }
        let what = match mirror {
            Mirror::Elements(_) => "array stride",
            _ => "block size",
        };
        writeln!(
            s,
            "const _: () = assert!(\n    std::mem::size_of::<{path}>() == {size},\n    \
             \"{path} is not the GLSL {what} of {size} bytes\"\n);"
        )
        .unwrap();
    }
    s
}

/// `v`'s SPIR-V; `optimise` off keeps the debug names (the members of the
/// mirrored blocks), which the optimiser strips.
/// Vulkan 1.1 SPIR-V, warnings as errors, optimised or not.
fn compile_options(optimise: bool) -> shaderc::CompileOptions<'static> {
    let mut options = shaderc::CompileOptions::new().expect("shaderc: cannot create options");
    options.set_target_env(
        shaderc::TargetEnv::Vulkan,
        shaderc::EnvVersion::Vulkan1_1 as u32,
    );
    options.set_optimization_level(if optimise {
        shaderc::OptimizationLevel::Performance
    } else {
        shaderc::OptimizationLevel::Zero
    });
    options.set_warnings_as_errors();
    options
}

fn compile(
    compiler: &shaderc::Compiler,
    dirs: &[PathBuf; 2],
    glsl: &Path,
    v: &Variant,
    optimise: bool,
) -> Vec<u32> {
    let path = glsl.join(v.row.file);
    let mut options = compile_options(optimise);
    for (axis, n) in ["X", "Y", "Z"].iter().zip(v.row.workgroup) {
        options.add_macro_definition(&format!("WORKGROUP_{axis}"), Some(&format!("{n}u")));
    }
    for d in &v.defines {
        let (key, value) = d.split_once('=').unwrap_or((d, "1"));
        options.add_macro_definition(key, Some(value));
    }
    let dirs = dirs.clone();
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
    compile_file(compiler, &path, &options)
        .unwrap_or_else(|e| {
            panic!(
                "shader variant {} ({}, {:?}):\n{e}",
                v.name, v.row.file, v.defines
            )
        })
        .as_binary()
        .to_vec()
}

/// The compute shader in `path` compiled to SPIR-V with `options`.
fn compile_file(
    compiler: &shaderc::Compiler,
    path: &Path,
    options: &shaderc::CompileOptions,
) -> Result<shaderc::CompilationArtifact, shaderc::Error> {
    let source = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    compiler.compile_into_spirv(
        &source,
        shaderc::ShaderKind::Compute,
        &path.display().to_string(),
        "main",
        Some(options),
    )
}

fn main() {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let glsl = root.join("glsl");
    let include_dir = glsl.join("include");
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    println!("cargo:rerun-if-changed=glsl");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rerun-if-changed=src/engine/table.rs");
    println!("cargo:rerun-if-changed=src/engine/pass_table.rs");
    for entry in std::fs::read_dir(&include_dir).unwrap() {
        println!("cargo:rerun-if-changed={}", entry.unwrap().path().display());
    }

    let generated_include = out.join("glsl");
    std::fs::create_dir_all(&generated_include).unwrap();
    std::fs::write(generated_include.join("bindings.glsl"), bindings_glsl()).unwrap();
    std::fs::write(out.join("resources.rs"), resources_rs()).unwrap();
    std::fs::write(out.join("kernels.rs"), kernels_rs()).unwrap();
    std::fs::write(out.join("pass.rs"), pass_rs()).unwrap();

    let compiler = shaderc::Compiler::new().expect("shaderc: cannot create a compiler");
    let dirs = [generated_include.clone(), include_dir.clone()];
    let variants = variants();
    let compiled: Vec<(Vec<u32>, Reflected)> = variants
        .iter()
        .map(|v| {
            let spirv = compile(&compiler, &dirs, &glsl, v, true);
            let reflected = reflect(&v.name, &spirv);
            (spirv, reflected)
        })
        .collect();
    let reflected: Vec<(&Variant, &Reflected)> =
        variants.iter().zip(compiled.iter().map(|c| &c.1)).collect();
    let mut problems: Vec<String> = reflected
        .iter()
        .flat_map(|(v, r)| pass_table::undeclared(v.row, &v.name, &r.uses, r.local_size))
        .collect();
    for row in PASSES {
        let uses: Vec<&[(usize, bool, bool)]> = reflected
            .iter()
            .filter(|(v, _)| std::ptr::eq(v.row, row))
            .map(|(_, r)| r.uses.as_slice())
            .collect();
        problems.extend(pass_table::unused_declarations(row, &uses));
    }
    assert!(
        problems.is_empty(),
        "the SPIR-V disagrees with the pass table (src/engine/pass_table.rs):\n  {}",
        problems.join("\n  ")
    );
    // The optimiser strips member names: the first variant that sees each
    // mirrored block is compiled once more without it, for the names.
    let named: Vec<Reflected> = (0..MIRRORS.len())
        .map(|i| {
            let v = reflected
                .iter()
                .find(|(_, r)| r.layouts.contains_key(&i))
                .unwrap_or_else(|| panic!("no shader variant uses the block of {}", MIRRORS[i].0))
                .0;
            reflect(&v.name, &compile(&compiler, &dirs, &glsl, v, false))
        })
        .collect();
    std::fs::write(out.join("layouts.rs"), layouts_rs(&reflected, &named)).unwrap();

    let mut table = String::from("// Generated by build.rs from the pass table.\n\n");
    let mut all =
        String::from("/// Every compiled variant.\npub const ALL: &[ShaderVariant] = &[\n");
    let mut passes = String::from(
        "/// Which variant runs which pass, for which problems (generated from\n\
         /// the pass table).\npub const PASS_VARIANTS: &[PassVariant] = &[\n",
    );
    for (v, (spirv, r)) in variants.iter().zip(&compiled) {
        let spv = out.join(format!("{}.spv", v.name.to_lowercase()));
        let bytes: Vec<u8> = spirv.iter().flat_map(|w| w.to_le_bytes()).collect();
        std::fs::write(&spv, bytes).expect("cannot write SPIR-V");
        write_variant(&mut table, v, r, &spv);
        writeln!(all, "    {},", v.name).unwrap();
        let opt = |o: Option<String>| o.map_or("None".to_string(), |s| format!("Some({s})"));
        writeln!(
            passes,
            "    PassVariant {{\n        pass: {},\n        lattice: {},\n        kernels: {},\n        \
             back: {},\n        model: {},\n        variant: {},\n    }},",
            v.pass,
            opt(v.spec.lattice.map(|l| format!("LatticeKind::{l}"))),
            opt(v.spec.kernels.map(|k| {
                let list: Vec<String> = k.iter().map(|k| format!("Kernel::{k}")).collect();
                format!("&[{}]", list.join(", "))
            })),
            opt(v.row.back.map(|b| format!("BackProjector::{b}"))),
            opt(v.spec.model.map(|m| format!("Model::{m}"))),
            v.name
        )
        .unwrap();
    }
    all.push_str("];\n\n");
    passes.push_str("];\n");
    table.push_str(&all);
    table.push_str(&passes);
    std::fs::write(out.join("shaders.rs"), table).expect("cannot write shaders.rs");
    std::fs::write(out.join("probes.rs"), probes_rs(&compiler, &glsl, &out)).unwrap();
}

/// The machine's own bounds (`glsl/probe/`, src/engine/probe.rs): standalone
/// shaders outside the pass table, each one constant of SPIR-V bytes.
fn probes_rs(compiler: &shaderc::Compiler, glsl: &Path, out: &Path) -> String {
    let mut s = String::from("// Generated by build.rs from glsl/probe/: do not edit.\n");
    for name in ["fma", "stream", "image_loads"] {
        let path = glsl.join("probe").join(format!("{name}.comp"));
        let artifact = compile_file(compiler, &path, &compile_options(true))
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let spv = out.join(format!("probe_{name}.spv"));
        std::fs::write(&spv, artifact.as_binary_u8()).expect("cannot write SPIR-V");
        writeln!(
            s,
            "/// `glsl/probe/{name}.comp`.\npub const {}: &[u8] = include_bytes!({spv:?});",
            name.to_uppercase()
        )
        .unwrap();
    }
    s
}

fn write_variant(table: &mut String, v: &Variant, r: &Reflected, spv: &Path) {
    let uses: Vec<String> = r
        .uses
        .iter()
        .map(|&(b, read, written)| {
            format!(
                "BindingUse {{ resource: Resource::{}, read: {read}, written: {written} }}",
                RESOURCES[b].name
            )
        })
        .collect();
    let row = PASSES.iter().position(|r| std::ptr::eq(r, v.row)).unwrap();
    writeln!(
        table,
        "/// `glsl/{file}` with {defines:?}.\npub const {name}: ShaderVariant = ShaderVariant {{\n    \
         name: {name:?},\n    file: {file:?},\n    row: {row},\n    defines: &{defines:?},\n    \
         workgroup: {workgroup:?},\n    uses: &[{uses}],\n    \
         spirv: include_bytes!({spv:?}),\n}};\n",
        name = v.name,
        file = v.row.file,
        defines = v.defines,
        workgroup = r.local_size,
        uses = uses.join(", "),
        spv = spv.display().to_string()
    )
    .unwrap();
}

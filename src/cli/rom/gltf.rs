//! `facetwin rom gltf`: the ROM's face as glTF 2.0, the modes as morph targets.

use std::path::PathBuf;

use clap::Args;

use crate::files::write_atomically as write_atomic;
use crate::rom::gltf::{gltf_parts, to_glb};
use crate::{Error, Result};

/// Export the ROM's face as glTF 2.0: the rest skin, the mean displacement and the modes as
/// morph targets (mm; the node scales to metres). `.glb` writes one binary file; any other name
/// writes the JSON document and its buffer next to it as NAME.bin.
#[derive(Args, Debug)]
pub struct GltfArgs {
    /// The ROM (.ftr).
    pub file: PathBuf,
    /// FACE.gltf (with FACE.bin) or FACE.glb.
    #[arg(long, value_name = "FACE.gltf")]
    pub out: PathBuf,
}

pub fn run_gltf(args: &GltfArgs) -> Result<()> {
    let (rom, _) = super::read_rom(&args.file)?;
    let glb = args
        .out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("glb"));
    let invalid = |e: crate::rom::RomError| Error::Invalid(format!("{}: {e}", args.file.display()));
    if glb {
        let parts = gltf_parts(&rom, None).map_err(invalid)?;
        let bytes = to_glb(&parts);
        write_atomic(&args.out, &bytes)?;
        println!(
            "wrote {} ({} bytes; {} vertices, {} triangles, {} morph targets: mean + {} modes)",
            args.out.display(),
            bytes.len(),
            rom.vertex_count(),
            rom.skin.triangles.len(),
            rom.mode_count() + 1,
            rom.mode_count()
        );
        return Ok(());
    }
    let bin_path = args.out.with_extension("bin");
    let bin_name = bin_path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "face.bin".into());
    let parts = gltf_parts(&rom, Some(&bin_name)).map_err(invalid)?;
    let text = serde_json::to_vec_pretty(&parts.document)
        .map_err(|e| Error::Invalid(format!("cannot write the glTF document: {e}")))?;
    write_atomic(&bin_path, &parts.buffer)?;
    write_atomic(&args.out, &text)?;
    println!(
        "wrote {} and {} ({} vertices, {} triangles, {} morph targets: mean + {} modes)",
        args.out.display(),
        bin_path.display(),
        rom.vertex_count(),
        rom.skin.triangles.len(),
        rom.mode_count() + 1,
        rom.mode_count()
    );
    Ok(())
}

//! The ROM's face as glTF 2.0 with the modes as morph targets, for any glTF viewer or Blender.
//!
//! One mesh, one triangle primitive: `POSITION` is the rest skin (mm in the buffer; the node
//! scales by 0.001 so the scene is in metres as glTF requires), `indices` its triangles. Morph
//! target 0 is the ROM's mean displacement, target `k` (1-based) its mode `k`, both in mm.
//! The ROM's displacement for inputs `x` is `mean + sum_k c_k(x) mode_k`, so the morph weights
//! are `1` for target 0 and the reduced coordinates `c_k(x)` for the modes; the file's default
//! weights are those of the inputs' defaults (the face the page starts with). The weights for
//! other inputs come from the `.ftr` interpolation (`facetwin rom eval`); `extras` names the inputs.
//!
//! [`gltf_parts`] builds the JSON document and the binary buffer; [`to_glb`] packs them in one
//! `.glb` file, or the document can reference a separate `.bin` file by name.

use serde_json::{json, Value};

use super::eval::Evaluator;
use super::format::RomFile;
use super::RomError;

const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const TRIANGLES: u32 = 4;

/// The glTF JSON document and its one binary buffer.
pub struct GltfParts {
    pub document: Value,
    pub buffer: Vec<u8>,
}

/// Builds the document and buffer; `buffer_uri` is the `.bin` file name the document refers to,
/// `None` for a `.glb` (the buffer is the file's binary chunk).
pub fn gltf_parts(rom: &RomFile, buffer_uri: Option<&str>) -> Result<GltfParts, RomError> {
    rom.validate()?;
    let n = rom.vertex_count();
    let mut evaluator = Evaluator::new(rom)?;
    let mut scratch = vec![0.0f32; 3 * n];
    evaluator.evaluate(&evaluator.defaults(), &mut scratch)?;
    let default_coordinates = evaluator.reduced_coordinates().to_vec();

    let mut builder = BufferBuilder::default();
    let positions: Vec<f32> = rom.skin.positions.iter().flatten().copied().collect();
    let position = builder.vec3(&positions, "rest skin (mm)");
    let indices: Vec<u32> = rom.skin.triangles.iter().flatten().copied().collect();
    let index = builder.indices(&indices);
    let mut targets =
        vec![json!({ "POSITION": builder.vec3(&rom.mean, "mean displacement (mm)") })];
    let mut names = vec![Value::from("mean")];
    for k in 0..rom.mode_count() {
        let mode: Vec<f32> = (0..3 * n).map(|j| rom.modes.value(k, j, n)).collect();
        let name = format!("mode{}", k + 1);
        targets.push(json!({ "POSITION": builder.vec3(&mode, &name) }));
        names.push(Value::from(name));
    }
    let weights: Vec<f64> = std::iter::once(1.0)
        .chain(default_coordinates.iter().copied())
        .collect();
    let mut buffer = json!({ "byteLength": builder.bytes.len() });
    if let Some(uri) = buffer_uri {
        buffer["uri"] = Value::from(uri);
    }
    let inputs: Vec<Value> = rom
        .header
        .inputs
        .iter()
        .map(|i| json!({"name": i.name, "unit": i.unit, "min": i.min, "max": i.max, "default": i.default}))
        .collect();
    let document = json!({
        "asset": {
            "version": "2.0",
            "generator": format!("facetwin {}", env!("CARGO_PKG_VERSION")),
            "extras": {
                "source": "facetwin reduced order model (.ftr)",
                "model": rom.header.provenance.model,
                "scenario": rom.header.provenance.scenario,
            },
        },
        "scene": 0,
        "scenes": [{ "nodes": [0] }],
        "nodes": [{ "name": "face", "mesh": 0, "scale": [0.001, 0.001, 0.001] }],
        "meshes": [{
            "name": "face skin",
            "primitives": [{
                "attributes": { "POSITION": position },
                "indices": index,
                "mode": TRIANGLES,
                "targets": targets,
            }],
            "weights": weights,
            "extras": {
                "targetNames": names,
                "units": "mm in the buffer, node scale 0.001 to metres",
                "weights": "target 0 (mean) has weight 1; target k has the ROM's reduced coordinate k for the inputs, from the .ftr interpolation (facetwin rom eval); the defaults are the inputs' defaults",
                "inputs": inputs,
            },
        }],
        "buffers": [buffer],
        "bufferViews": builder.views,
        "accessors": builder.accessors,
    });
    Ok(GltfParts {
        document,
        buffer: builder.bytes,
    })
}

/// Packs a document and its buffer as binary glTF (`.glb`: header, JSON chunk, BIN chunk).
pub fn to_glb(parts: &GltfParts) -> Vec<u8> {
    let mut json = serde_json::to_vec(&parts.document).unwrap_or_default();
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    let mut bin = parts.buffer.clone();
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    out
}

/// Appends arrays to one buffer, each in its own view with its accessor.
#[derive(Default)]
struct BufferBuilder {
    bytes: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl BufferBuilder {
    fn view(&mut self, data: &[u8], target: u32) -> usize {
        let offset = self.bytes.len();
        self.bytes.extend_from_slice(data);
        while self.bytes.len() % 4 != 0 {
            self.bytes.push(0);
        }
        self.views.push(json!({
            "buffer": 0, "byteOffset": offset, "byteLength": data.len(), "target": target,
        }));
        self.views.len() - 1
    }

    /// A VEC3 float accessor with the min and max glTF requires of positions and targets.
    fn vec3(&mut self, values: &[f32], name: &str) -> usize {
        let view = self.view(bytemuck::cast_slice(values), ARRAY_BUFFER);
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        for v in values.chunks_exact(3) {
            for c in 0..3 {
                min[c] = min[c].min(v[c]);
                max[c] = max[c].max(v[c]);
            }
        }
        if values.is_empty() {
            (min, max) = ([0.0; 3], [0.0; 3]);
        }
        self.accessors.push(json!({
            "name": name, "bufferView": view, "componentType": FLOAT,
            "count": values.len() / 3, "type": "VEC3", "min": min, "max": max,
        }));
        self.accessors.len() - 1
    }

    fn indices(&mut self, values: &[u32]) -> usize {
        let view = self.view(bytemuck::cast_slice(values), ELEMENT_ARRAY_BUFFER);
        self.accessors.push(json!({
            "name": "triangles", "bufferView": view, "componentType": UNSIGNED_INT,
            "count": values.len(), "type": "SCALAR",
        }));
        self.accessors.len() - 1
    }
}

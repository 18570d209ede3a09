//! CPU-side geometry of a frame: vertex layouts, smooth normals of the displaced skin, the
//! displacement colour map, and the overlay shapes (thread tubes, landmark markers).
//!
//! Positions are in millimetres, in the ROM's frame. Everything here is plain data so that it can be
//! tested without a GPU.

use bytemuck::{Pod, Zeroable};
use glam::Vec3;

/// A vertex of the displaced skin (and of the overlays): position and normal in mm, colour as sRGB
/// bytes (the colour map for the skin, the marker colour for overlays).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct ShadedVertex {
    pub position: [f32; 3],
    pub normal: [f32; 3],
    pub color: [u8; 4],
}

impl ShadedVertex {
    pub const ATTRIBUTES: [wgpu::VertexAttribute; 3] =
        wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Unorm8x4];

    pub fn layout() -> wgpu::VertexBufferLayout<'static> {
        wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<ShadedVertex>() as wgpu::BufferAddress,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &Self::ATTRIBUTES,
        }
    }
}

/// The layout of the static texture-coordinate buffer of the skin (location 3).
pub fn uv_layout() -> wgpu::VertexBufferLayout<'static> {
    const ATTRIBUTES: [wgpu::VertexAttribute; 1] = wgpu::vertex_attr_array![3 => Float32x2];
    wgpu::VertexBufferLayout {
        array_stride: std::mem::size_of::<[f32; 2]>() as wgpu::BufferAddress,
        step_mode: wgpu::VertexStepMode::Vertex,
        attributes: &ATTRIBUTES,
    }
}

/// Area-weighted vertex normals of a triangulated surface (counter-clockwise seen from outside).
///
/// The cross product of two edges is twice the triangle's area times its normal, so summing it
/// weights each face by its area; this is what keeps the shading smooth on a displaced surface with
/// uneven triangles. Vertices that belong to no triangle get +z.
pub fn smooth_normals(positions: &[[f32; 3]], triangles: &[[u32; 3]], normals: &mut Vec<[f32; 3]>) {
    normals.clear();
    normals.resize(positions.len(), [0.0; 3]);
    for t in triangles {
        let [a, b, c] = t.map(|i| Vec3::from(positions[i as usize]));
        let n = (b - a).cross(c - a);
        for &i in t {
            let acc = &mut normals[i as usize];
            acc[0] += n.x;
            acc[1] += n.y;
            acc[2] += n.z;
        }
    }
    for n in normals.iter_mut() {
        let v = Vec3::from(*n);
        let len = v.length();
        *n = if len > 0.0 {
            (v / len).into()
        } else {
            [0.0, 0.0, 1.0]
        };
    }
}

/// Stops of the colour map of the displacement magnitude (0 at the first, full scale at the last):
/// a perceptually ordered dark-blue -> teal -> yellow -> red ramp, readable on skin and texture.
pub const COLORMAP_STOPS: [[u8; 3]; 6] = [
    [48, 18, 59],
    [40, 111, 194],
    [31, 190, 170],
    [164, 224, 63],
    [249, 168, 36],
    [180, 24, 12],
];

/// The colour of a displacement magnitude `t` in [0, 1] of the full scale (clamped), sRGB bytes.
pub fn colormap(t: f32) -> [u8; 3] {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (COLORMAP_STOPS.len() - 1) as f32;
    let i = (x.floor() as usize).min(COLORMAP_STOPS.len() - 2);
    let f = x - i as f32;
    let (a, b) = (COLORMAP_STOPS[i], COLORMAP_STOPS[i + 1]);
    std::array::from_fn(|k| (a[k] as f32 + (b[k] as f32 - a[k] as f32) * f).round() as u8)
}

/// Fills `out` with the skin's vertices: displaced positions, their smooth normals and the colour of
/// each displacement magnitude over `full_scale_mm` (and that fraction, 0..1, in alpha).
///
/// `rest` and `displacement` are per vertex in mm; `normals` is scratch space reused between calls.
pub fn shade_skin(
    rest: &[[f32; 3]],
    displacement: &[[f32; 3]],
    triangles: &[[u32; 3]],
    full_scale_mm: f32,
    positions: &mut Vec<[f32; 3]>,
    normals: &mut Vec<[f32; 3]>,
    out: &mut Vec<ShadedVertex>,
) {
    positions.clear();
    positions.extend(
        rest.iter()
            .zip(displacement)
            .map(|(p, d)| [p[0] + d[0], p[1] + d[1], p[2] + d[2]]),
    );
    smooth_normals(positions, triangles, normals);
    let scale = if full_scale_mm > 0.0 {
        1.0 / full_scale_mm
    } else {
        0.0
    };
    out.clear();
    out.extend(
        positions
            .iter()
            .zip(normals.iter())
            .zip(displacement)
            .map(|((p, n), d)| {
                let t = Vec3::from(*d).length() * scale;
                let [r, g, b] = colormap(t);
                ShadedVertex {
                    position: *p,
                    normal: *n,
                    // Alpha: the magnitude's fraction of full scale, so that the map can fade in
                    // over the patient's texture from zero displacement up.
                    color: [r, g, b, (t.clamp(0.0, 1.0) * 255.0).round() as u8],
                }
            }),
    );
}

/// Triangle geometry of the overlays (threads and landmark markers), rebuilt when the skin moves.
#[derive(Clone, Debug, Default)]
pub struct OverlayMesh {
    pub vertices: Vec<ShadedVertex>,
    pub indices: Vec<u32>,
}

impl OverlayMesh {
    pub fn clear(&mut self) {
        self.vertices.clear();
        self.indices.clear();
    }

    /// A tube of `radius` mm along a polyline, `sides` facets around, closed by no caps (threads are
    /// thin; the ends are hidden in the tissue).
    pub fn add_tube(&mut self, path: &[Vec3], radius: f32, sides: u32, color: [u8; 4]) {
        if path.len() < 2 || sides < 3 {
            return;
        }
        let base = self.vertices.len() as u32;
        let mut previous_normal: Option<Vec3> = None;
        for (k, &p) in path.iter().enumerate() {
            let tangent = tube_tangent(path, k);
            // Parallel transport of the ring's frame keeps the tube from twisting at bends.
            let normal = match previous_normal {
                Some(n) => (n - tangent * n.dot(tangent)).try_normalize(),
                None => None,
            }
            .unwrap_or_else(|| tangent.any_orthonormal_vector());
            previous_normal = Some(normal);
            let binormal = tangent.cross(normal);
            for s in 0..sides {
                let angle = s as f32 / sides as f32 * std::f32::consts::TAU;
                let dir = normal * angle.cos() + binormal * angle.sin();
                self.vertices.push(ShadedVertex {
                    position: (p + dir * radius).into(),
                    normal: dir.into(),
                    color,
                });
            }
        }
        for k in 0..path.len() as u32 - 1 {
            for s in 0..sides {
                let a = base + k * sides + s;
                let b = base + k * sides + (s + 1) % sides;
                let c = a + sides;
                let d = b + sides;
                self.indices.extend_from_slice(&[a, b, d, a, d, c]);
            }
        }
    }

    /// An octahedron of `radius` mm centred on `centre`: a marker visible from every side.
    pub fn add_marker(&mut self, centre: Vec3, radius: f32, color: [u8; 4]) {
        const AXES: [Vec3; 6] = [
            Vec3::X,
            Vec3::NEG_X,
            Vec3::Y,
            Vec3::NEG_Y,
            Vec3::Z,
            Vec3::NEG_Z,
        ];
        // Faces as (x-axis, y-axis, z-axis) picks, each ordered counter-clockwise from outside.
        const FACES: [[usize; 3]; 8] = [
            [0, 2, 4],
            [2, 1, 4],
            [1, 3, 4],
            [3, 0, 4],
            [2, 0, 5],
            [1, 2, 5],
            [3, 1, 5],
            [0, 3, 5],
        ];
        for face in FACES {
            let base = self.vertices.len() as u32;
            let normal = (AXES[face[0]] + AXES[face[1]] + AXES[face[2]]).normalize();
            for &a in &face {
                self.vertices.push(ShadedVertex {
                    position: (centre + AXES[a] * radius).into(),
                    normal: normal.into(),
                    color,
                });
            }
            self.indices.extend_from_slice(&[base, base + 1, base + 2]);
        }
    }
}

fn tube_tangent(path: &[Vec3], k: usize) -> Vec3 {
    let before = path[k.saturating_sub(1)];
    let after = path[(k + 1).min(path.len() - 1)];
    (after - before).try_normalize().unwrap_or(Vec3::Z)
}

/// A procedural face-like test surface: an ellipsoid (open at the poles) of half-axes `radii` mm (x left-right, y
/// front-back, z up), `rings` x `segments` quads, with texture coordinates from the angles. Used by
/// the browser tests and as the page's placeholder before a ROM is loaded.
pub fn ellipsoid(radii: Vec3, rings: u32, segments: u32) -> ProceduralMesh {
    let mut mesh = ProceduralMesh::default();
    // The poles are left open (a few degrees): a pole row of coincident vertices would make
    // degenerate triangles, and a face mask is open there anyway.
    const POLE_GAP: f32 = 0.03;
    for r in 0..=rings {
        let v = r as f32 / rings as f32;
        let polar = (POLE_GAP + (1.0 - 2.0 * POLE_GAP) * v) * std::f32::consts::PI;
        for s in 0..=segments {
            let u = s as f32 / segments as f32;
            let azimuth = u * std::f32::consts::TAU;
            let unit = Vec3::new(
                polar.sin() * azimuth.sin(),
                polar.sin() * azimuth.cos(),
                polar.cos(),
            );
            mesh.positions.push((unit * radii).into());
            mesh.uvs.push([u, v]);
        }
    }
    let row = segments + 1;
    for r in 0..rings {
        for s in 0..segments {
            let a = r * row + s;
            let b = a + 1;
            let c = a + row;
            let d = c + 1;
            // Counter-clockwise seen from outside for the parametrisation above.
            mesh.triangles.push([a, b, c]);
            mesh.triangles.push([b, d, c]);
        }
    }
    mesh
}

/// A triangulated surface with texture coordinates (mm).
#[derive(Clone, Debug, Default)]
pub struct ProceduralMesh {
    pub positions: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    pub uvs: Vec<[f32; 2]>,
}

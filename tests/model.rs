#![cfg(not(target_arch = "wasm32"))]
//! The generic face model built from the MediaPipe canonical face (../shared/data, or ./data after
//! `facetwin data fetch`). One default-resolution build is shared by the tests.

use std::path::PathBuf;
use std::sync::OnceLock;

use facetwin::mesh::face_model::MuscleShape;
use facetwin::mesh::quality::{element_qualities, summarise};
use facetwin::mesh::{FaceModel, TriSurface, Vec3};
use facetwin::model::canonical::read_canonical_face;
use facetwin::model::depth::{DepthField, DEPTH_TABLE};
use facetwin::model::generic::{build, BuildReport, GenericOptions};
use facetwin::model::landmarks::TPS_LANDMARKS;
use facetwin::model::layers::{element_layers, layer_thicknesses, LAYERS};
use facetwin::model::muscles::muscle_names;

/// The scaled Jacobian every element of the generic model must exceed.
const MIN_SCALED_JACOBIAN: f64 = 0.25;

fn canonical_face_path() -> PathBuf {
    facetwin::imaging::samples::require(facetwin::imaging::samples::MEDIAPIPE_OBJ).unwrap()
}

fn default_build() -> &'static (FaceModel, BuildReport) {
    static BUILD: OnceLock<(FaceModel, BuildReport)> = OnceLock::new();
    BUILD.get_or_init(|| build(&canonical_face_path(), &GenericOptions::default()).unwrap())
}

fn surface() -> &'static TriSurface {
    static SURFACE: OnceLock<TriSurface> = OnceLock::new();
    SURFACE.get_or_init(|| read_canonical_face(&canonical_face_path()).unwrap())
}

fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}

fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Distance from `p` to the triangle `abc` (Ericson, Real-Time Collision Detection, 5.1.5).
fn point_triangle_distance(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> f64 {
    let (ab, ac, ap) = (sub(b, a), sub(c, a), sub(p, a));
    let (d1, d2) = (dot(ab, ap), dot(ac, ap));
    let at = |s: f64, t: f64| {
        norm(sub(
            p,
            [
                a[0] + s * ab[0] + t * ac[0],
                a[1] + s * ab[1] + t * ac[1],
                a[2] + s * ab[2] + t * ac[2],
            ],
        ))
    };
    if d1 <= 0.0 && d2 <= 0.0 {
        return norm(ap);
    }
    let bp = sub(p, b);
    let (d3, d4) = (dot(ab, bp), dot(ac, bp));
    if d3 >= 0.0 && d4 <= d3 {
        return norm(bp);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return at(d1 / (d1 - d3), 0.0);
    }
    let cp = sub(p, c);
    let (d5, d6) = (dot(ab, cp), dot(ac, cp));
    if d6 >= 0.0 && d5 <= d6 {
        return norm(cp);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return at(0.0, d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return at(1.0 - w, w);
    }
    let denom = 1.0 / (va + vb + vc);
    at(vb * denom, vc * denom)
}

fn distance_to_canonical(p: Vec3) -> f64 {
    let s = surface();
    s.triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|v| s.positions[v as usize]);
            point_triangle_distance(p, a, b, c)
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn default_model_is_large_enough() {
    let (model, _) = default_build();
    assert!(
        model.mesh.node_count() >= 8000,
        "{} nodes",
        model.mesh.node_count()
    );
    assert!(
        model.mesh.element_count() >= 12000,
        "{} elements",
        model.mesh.element_count()
    );
}

#[test]
fn every_jacobian_is_positive_and_scaled_jacobian_is_above_threshold() {
    let (model, report) = default_build();
    let qualities = element_qualities(&model.mesh);
    for (e, q) in qualities.iter().enumerate() {
        assert!(
            q.min_corner_jacobian > 0.0 && q.min_gauss_jacobian > 0.0,
            "element {} has Jacobian {} (corner) {} (Gauss)",
            model.mesh.element_ids[e],
            q.min_corner_jacobian,
            q.min_gauss_jacobian
        );
    }
    let summary = summarise(&qualities, 0.3);
    assert_eq!(summary.inverted, 0);
    assert!(
        summary.min_scaled_jacobian > MIN_SCALED_JACOBIAN,
        "min scaled Jacobian {}",
        summary.min_scaled_jacobian
    );
    assert_eq!(summary, report.quality);
}

#[test]
fn named_sets_and_landmarks_exist_and_are_not_empty() {
    let (model, _) = default_build();
    for name in LAYERS.iter().map(|s| s.to_string()).chain(muscle_names()) {
        let set = model.mesh.element_set(&name).unwrap();
        assert!(!set.is_empty(), "element set {name} is empty");
    }
    for base in [
        "zygomaticus_major",
        "zygomaticus_minor",
        "levator_labii_superioris",
        "risorius",
        "orbicularis_oris",
        "buccinator",
        "depressor_anguli_oris",
        "mentalis",
    ] {
        for side in ["left", "right"] {
            assert!(model
                .mesh
                .element_sets
                .contains_key(&format!("{base}_{side}")));
        }
    }
    for name in [
        "bone_attached",
        "mandible_attached",
        "maxilla_attached",
        "orbit_held",
        "nasal_cartilage_held",
        "fascia_held",
        "free",
        "skin_surface",
    ] {
        assert!(
            !model.mesh.node_set(name).unwrap().is_empty(),
            "node set {name}"
        );
    }
    let mut names: Vec<String> = TPS_LANDMARKS.iter().map(|s| s.to_string()).collect();
    names.extend(
        ["cheilion_left", "cheilion_right", "subnasale", "pogonion"]
            .iter()
            .map(|s| s.to_string()),
    );
    names.extend((1..=68).map(|k| format!("ibug_{k:02}")));
    for name in names {
        assert!(model.landmarks.contains_key(&name), "landmark {name}");
    }
    assert_eq!(model.materials.len(), 4);
}

#[test]
fn layers_partition_the_elements_and_muscles_lie_in_the_muscle_layer() {
    let (model, _) = default_build();
    let layers = model.element_layers();
    assert!(layers.iter().all(Option::is_some));
    let muscle_layer = LAYERS.len() as u8 - 1;
    let mut owner = vec![None; model.mesh.element_count()];
    for name in muscle_names() {
        for &e in model.mesh.element_set(&name).unwrap() {
            assert_eq!(layers[e as usize], Some(muscle_layer), "{name}");
            assert!(owner[e as usize].is_none(), "element {e} in two muscles");
            owner[e as usize] = Some(name.clone());
        }
    }
    for (e, f) in model.fibres.iter().enumerate() {
        if owner[e].is_none() {
            assert_eq!(*f, [0.0; 3], "element {e} has a fibre but no muscle");
        }
    }
}

#[test]
fn fibres_are_unit_and_follow_the_muscles() {
    let (model, _) = default_build();
    let ring_centre_axis = |p: Vec3, c: Vec3| sub(p, c);
    for muscle in &model.muscles {
        let set = model.mesh.element_set(&muscle.name).unwrap();
        let mut sum = 0.0;
        for &e in set {
            let f = model.fibres[e as usize];
            // Measured 2.2e-16 (round-off); bound 5 ulp.
            assert!(
                (norm(f) - 1.0).abs() < 1e-15,
                "{}: fibre {f:?}",
                muscle.name
            );
            match muscle.shape {
                MuscleShape::Band { .. } => {
                    let axis = sub(muscle.insertion, muscle.origin);
                    let c = dot(f, axis) / norm(axis);
                    // Measured at worst 30 degrees (cosine 0.864); bound 37 degrees.
                    assert!(
                        c > 0.8,
                        "{}: fibre at {:.0}° from origin->insertion",
                        muscle.name,
                        c.acos().to_degrees()
                    );
                    sum += c;
                }
                MuscleShape::Ring => {
                    // Circumferential: nearly perpendicular to the radius in the frontal plane.
                    let nodes = model.mesh.elements[e as usize].node_slice();
                    let mut p = [0.0; 3];
                    for &n in nodes {
                        let q = model.mesh.positions[n as usize];
                        p = [p[0] + q[0] / 8.0, p[1] + q[1] / 8.0, p[2] + q[2] / 8.0];
                    }
                    let mut r = ring_centre_axis(p, muscle.origin);
                    r[2] = 0.0;
                    let mut f2 = f;
                    f2[2] = 0.0;
                    let c = norm(cross(r, f2)) / (norm(r) * norm(f2));
                    sum += c;
                }
            }
        }
        let mean = sum / set.len() as f64;
        // Measured at worst 0.976.
        assert!(mean > 0.95, "{}: mean alignment {mean}", muscle.name);
    }
}

#[test]
fn model_is_left_right_symmetric() {
    let (model, _) = default_build();
    let positions = &model.mesh.positions;
    // Mirror every node and find its image among the nodes (sorted by y then z for speed).
    let mut order: Vec<usize> = (0..positions.len()).collect();
    order.sort_by(|&a, &b| positions[a][1].total_cmp(&positions[b][1]));
    for p in positions {
        let m = [-p[0], p[1], p[2]];
        let start = order.partition_point(|&k| positions[k][1] < m[1] - 1e-6);
        let found = order[start..]
            .iter()
            .take_while(|&&k| positions[k][1] <= m[1] + 1e-6)
            .any(|&k| norm(sub(positions[k], m)) < 1e-6);
        assert!(found, "no mirror image of node at {p:?}");
    }
    for (name, l) in &model.landmarks {
        if let Some(base) = name.strip_suffix("_left") {
            let right = &model.landmarks[&format!("{base}_right")];
            let m = [-right.position[0], right.position[1], right.position[2]];
            // Measured 0 (mirrored exactly); bound a few ulp of 100 mm.
            assert!(norm(sub(l.position, m)) < 1e-13, "{name}");
        }
    }
    for base in muscle_names()
        .iter()
        .filter_map(|n| n.strip_suffix("_left"))
    {
        let left = model
            .mesh
            .element_set(&format!("{base}_left"))
            .unwrap()
            .len();
        let right = model
            .mesh
            .element_set(&format!("{base}_right"))
            .unwrap()
            .len();
        assert_eq!(left, right, "{base}");
    }
}

#[test]
fn skin_nodes_and_landmarks_lie_on_the_mediapipe_surface() {
    let (model, _) = default_build();
    for &n in model.mesh.node_set("skin_surface").unwrap() {
        let d = distance_to_canonical(model.mesh.positions[n as usize]);
        // Measured at worst 0.046 mm; 3.3x.
        assert!(d < 0.15, "skin node {n} is {d} mm off the canonical face");
    }
    let skin: std::collections::HashSet<u32> = model
        .mesh
        .node_set("skin_surface")
        .unwrap()
        .iter()
        .copied()
        .collect();
    for (name, l) in &model.landmarks {
        assert!(skin.contains(&l.node), "landmark {name} is not a skin node");
        assert_eq!(l.position, model.mesh.positions[l.node as usize]);
    }
    // Landmarks off the openings sit within a cell diagonal of their MediaPipe vertex (menton
    // lies on the silhouette, up to one cell beyond the last row of whole cells).
    let s = surface();
    let spacing = model.provenance.parameters["grid_spacing_mm"];
    for (name, v) in [
        ("nasion", 168),
        ("pogonion", 199),
        ("menton", 152),
        ("subnasale", 2),
    ] {
        let d = norm(sub(model.landmarks[name].position, s.positions[v]));
        assert!(
            d < spacing * 2f64.sqrt(),
            "{name} is {d} mm from MediaPipe vertex {v}"
        );
    }
}

#[test]
fn layer_thicknesses_match_the_cited_depths() {
    let (model, _) = default_build();
    let skin = model.mesh.node_set("skin_surface").unwrap();
    let s = skin.len();
    let s_pos = surface();
    let field = DepthField::new(&s_pos.positions);
    let limited = model.mesh.node_set("depth_limited").unwrap();
    let mut limited_anchors = 0;
    let mut checked = 0;
    // Node layers skin (0) to bone (`deepest`); `tissue_of[l]` is element layer l's tissue.
    let deepest = model.mesh.node_count() / s - 1;
    let tissue_of = element_layers(deepest - 3);
    assert_eq!(tissue_of.len(), deepest);
    for entry in DEPTH_TABLE {
        let target = s_pos.positions[entry.vertex as usize];
        let (n, d) = (0..s)
            .map(|n| (n, norm(sub(model.mesh.positions[n], target))))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        if d > 3.0 {
            continue; // the landmark lies in an opening or off the grid
        }
        let column: Vec<Vec3> = (0..=deepest)
            .map(|k| model.mesh.positions[k * s + n])
            .collect();
        let total = norm(sub(column[deepest], column[0]));
        if limited.binary_search(&(n as u32)).is_ok() {
            // Shortened by the construction (recorded in `depth_limited`): not by much (measured
            // to 86 % of the table's depth).
            assert!(
                total >= 0.8 * entry.depth,
                "{}: depth limited to {total:.2} mm, table {} mm",
                entry.name,
                entry.depth
            );
            limited_anchors += 1;
        } else {
            // Measured at worst 0.64 % off; 2.3x.
            assert!(
                (total - entry.depth).abs() <= 0.015 * entry.depth,
                "{}: depth {total:.2} mm, table {} mm",
                entry.name,
                entry.depth
            );
        }
        // The split into layers is that of the blended depth at the node, scaled to the column.
        let blended = field.at(column[0]);
        let expected = layer_thicknesses(blended).map(|t| t * total / blended.total);
        for k in 0..4 {
            // A tissue split into several hexahedra: the sum of their heights. Measured at worst
            // 4.4e-15 mm (round-off); bound about 10 ulp of the 10 mm columns.
            let t: f64 = (0..deepest)
                .filter(|&l| tissue_of[l] == k)
                .map(|l| norm(sub(column[l + 1], column[l])))
                .sum();
            assert!(
                (t - expected[k]).abs() <= 2e-14,
                "{} layer {}: {t:.2} mm, expected {:.2}",
                entry.name,
                LAYERS[k],
                expected[k]
            );
        }
        // The fat is split into equal hexahedra.
        let fat: Vec<usize> = (0..deepest).filter(|&l| tissue_of[l] == 2).collect();
        let fat_total: f64 = fat
            .iter()
            .map(|&l| norm(sub(column[l + 1], column[l])))
            .sum();
        for &l in &fat {
            let h = norm(sub(column[l + 1], column[l]));
            let share = fat_total / fat.len() as f64;
            // Measured at worst 6.7e-15 mm (round-off); 3x.
            assert!(
                (h - share).abs() <= 2e-14,
                "{}: fat layer {l} {h:.3} mm of {fat_total:.3}",
                entry.name
            );
        }
        checked += 1;
    }
    assert!(
        checked >= 20,
        "only {checked} of 24 depth landmarks checked"
    );
    assert!(
        limited_anchors <= 2,
        "{limited_anchors} depth landmarks limited"
    );
}

#[test]
fn attachments_partition_the_bone_surface() {
    let (model, _) = default_build();
    let s = model.mesh.node_set("skin_surface").unwrap().len();
    // The deepest node layer: the last `s` nodes (skin first, bone last).
    let n = model.mesh.node_count() as u32;
    let deep: Vec<u32> = (n - s as u32..n).collect();
    let bone = model.mesh.node_set("bone_attached").unwrap();
    let free = model.mesh.node_set("free").unwrap();
    let orbit = model.mesh.node_set("orbit_held").unwrap();
    let nose = model.mesh.node_set("nasal_cartilage_held").unwrap();
    let fascia = model.mesh.node_set("fascia_held").unwrap();
    let mut union: Vec<u32> = bone
        .iter()
        .chain(free)
        .chain(orbit)
        .chain(nose)
        .chain(fascia)
        .copied()
        .collect();
    union.sort_unstable();
    assert_eq!(
        union, deep,
        "bone_attached, orbit_held, nasal_cartilage_held, fascia_held and free must partition the deepest node layer"
    );
    for set in ["mandible_attached", "maxilla_attached"] {
        for n in model.mesh.node_set(set).unwrap() {
            assert!(
                bone.binary_search(n).is_ok(),
                "{set} node {n} not bone-attached"
            );
        }
    }
    // The chin is on the mandible, the lips are free, the forehead is on the skull.
    let under = |name: &str| model.landmarks[name].node + n - s as u32;
    let mandible = model.mesh.node_set("mandible_attached").unwrap();
    assert!(mandible.binary_search(&under("pogonion")).is_ok());
    assert!(free.binary_search(&under("labrale_superius")).is_ok());
    assert!(bone.binary_search(&under("nasion")).is_ok());
    assert!(mandible.binary_search(&under("nasion")).is_err());
}

/// The deep nodes held like bone but not on bone: over the orbits (around the eye openings,
/// inside the orbital rim), over the nasal cartilage (the external nose below the nasal
/// bones) and on the deep fascia over the temporalis and the masseter (lateral to the eyes,
/// above and below the zygomatic arch, whose own columns stay on the bone). Disjoint from
/// `bone_attached` and `free` (and so from the mandible and the maxilla),
/// and together with `bone_attached` exactly the nodes `bone_attached` held before the split
/// (the deepest layer but the free nodes): every scenario holds the same nodes as before.
#[test]
fn held_sets_lie_over_the_orbits_the_nose_and_the_jaw_muscles_and_keep_the_held_nodes() {
    use facetwin::mesh::face_model::HELD_NOT_BONE_SETS;

    let (model, _) = default_build();
    let s = model.mesh.node_set("skin_surface").unwrap().len() as u32;
    let n = model.mesh.node_count() as u32;
    let set = |name: &str| model.mesh.node_set(name).unwrap().to_vec();
    let (bone, free, orbit, nose, fascia) = (
        set("bone_attached"),
        set("free"),
        set("orbit_held"),
        set("nasal_cartilage_held"),
        set("fascia_held"),
    );
    for (name, held) in [
        ("orbit_held", &orbit),
        ("nasal_cartilage_held", &nose),
        ("fascia_held", &fascia),
    ] {
        assert!(!held.is_empty(), "{name}");
        for v in held {
            assert!(
                bone.binary_search(v).is_err(),
                "{name} node {v} in bone_attached"
            );
            assert!(free.binary_search(v).is_err(), "{name} node {v} in free");
        }
    }
    assert!(orbit.iter().all(|v| nose.binary_search(v).is_err()));
    assert!(fascia
        .iter()
        .all(|v| nose.binary_search(v).is_err() && orbit.binary_search(v).is_err()));
    // The union of the held sets: the old bone_attached (the deepest layer but the free nodes),
    // what `held_nodes` gives the scenarios.
    let old_bone: Vec<u32> = (n - s..n)
        .filter(|v| free.binary_search(v).is_err())
        .collect();
    assert_eq!(model.held_nodes().unwrap(), old_bone);
    assert_eq!(
        HELD_NOT_BONE_SETS.map(|(name, _)| name),
        ["orbit_held", "nasal_cartilage_held", "fascia_held"]
    );
    // Where they lie, at their columns' skin points (node v - (n - s)).
    let skin_of = |v: u32| model.mesh.positions[(v - (n - s)) as usize];
    let landmark = |name: &str| model.landmarks[name].position;
    let eye: Vec<Vec3> = (37..=48)
        .map(|i| landmark(&format!("ibug_{i:02}")))
        .collect();
    let nearest_eye = |p: Vec3| {
        eye.iter()
            .map(|&e| norm(sub(p, e)))
            .fold(f64::MAX, f64::min)
    };
    for &v in &orbit {
        let d = nearest_eye(skin_of(v));
        assert!(
            d < 12.0,
            "orbit_held node {v} {d:.1} mm from the eye opening"
        );
    }
    for (i, &e) in eye.iter().enumerate() {
        let d = orbit
            .iter()
            .map(|&v| norm(sub(skin_of(v), e)))
            .fold(f64::MAX, f64::min);
        assert!(
            d < 4.0,
            "eye landmark {}: nearest orbit_held node {d:.1} mm",
            i + 37
        );
    }
    let (tip, nasion, subnasale) = (
        landmark("ibug_31"),
        landmark("nasion"),
        landmark("subnasale"),
    );
    for &v in &nose {
        let p = skin_of(v);
        assert!(p[0].abs() < 18.0, "nasal_cartilage_held node {v} at {p:?}");
        assert!(
            p[1] > subnasale[1] - 2.0 && p[1] < nasion[1] - 15.0,
            "{v} at {p:?}"
        );
        assert!(nearest_eye(p) > 12.0, "{v} at {p:?}");
    }
    // The nose tip is over cartilage; the nasion over the nasal bones; both held sets symmetric.
    let under = |name: &str| model.landmarks[name].node + n - s;
    assert!(nose.binary_search(&under("ibug_31")).is_ok(), "{tip:?}");
    assert!(bone.binary_search(&under("nasion")).is_ok());
    // The fascia lies lateral to the outer eye corners, above and below the zygomatic arch,
    // whose most lateral point (the zygion) stays on the bone, and above the commissures.
    let (zygion, exocanthion, cheilion) = (
        landmark("zygion_right"),
        landmark("exocanthion_right"),
        landmark("cheilion_right"),
    );
    assert!(bone.binary_search(&under("zygion_right")).is_ok());
    assert!(bone.binary_search(&under("zygion_left")).is_ok());
    let (mut above_arch, mut below_arch) = (0, 0);
    for &v in &fascia {
        let p = skin_of(v);
        assert!(
            p[0].abs() > exocanthion[0].abs(),
            "fascia_held node {v} at {p:?}"
        );
        assert!(
            p[1] > cheilion[1] && p[1] < nasion[1] + 25.0,
            "{v} at {p:?}"
        );
        above_arch += usize::from(p[1] > zygion[1] + 3.0);
        below_arch += usize::from(p[1] < zygion[1] - 3.0);
    }
    assert!(
        above_arch > 100 && below_arch > 100,
        "{above_arch} {below_arch}"
    );
    for held in [&orbit, &nose, &fascia] {
        let right = held.iter().filter(|&&v| skin_of(v)[0] < -1e-9).count();
        let left = held.iter().filter(|&&v| skin_of(v)[0] > 1e-9).count();
        assert_eq!(right, left);
        assert!(right > 0);
    }
}

#[test]
fn build_is_reproducible_and_the_file_round_trips() {
    let path = canonical_face_path();
    let options = GenericOptions {
        resolution: 0.5,
        ..Default::default()
    };
    let (a, _) = build(&path, &options).unwrap();
    let (b, _) = build(&path, &options).unwrap();
    let (ja, jb) = (a.to_json().unwrap(), b.to_json().unwrap());
    assert!(ja == jb, "two builds differ");
    let dir = std::env::temp_dir().join(format!("facetwin-model-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("generic.json");
    a.save(&file).unwrap();
    let back = FaceModel::load(&file).unwrap();
    // serde_json's default float parsing may differ in the last bit: compare with a tolerance.
    assert_eq!(back.mesh.elements, a.mesh.elements);
    assert_eq!(back.mesh.node_sets, a.mesh.node_sets);
    assert_eq!(back.mesh.element_sets, a.mesh.element_sets);
    assert_eq!(back.landmarks.len(), a.landmarks.len());
    // Measured 0; bound a last bit of 100 mm (positions) and of 1 (fibres).
    for (p, q) in back.mesh.positions.iter().zip(&a.mesh.positions) {
        assert!(norm(sub(*p, *q)) < 1e-13);
    }
    for (p, q) in back.fibres.iter().zip(&a.fibres) {
        assert!(norm(sub(*p, *q)) < 1e-15);
    }
    let vtu = dir.join("generic.vtu");
    facetwin::model::export::write_vtu(&a, &vtu).unwrap();
    let text = std::fs::read_to_string(&vtu).unwrap();
    assert!(text.contains(&format!("NumberOfCells=\"{}\"", a.mesh.element_count())));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_gives_clear_errors() {
    let err = build(
        std::path::Path::new("/nonexistent/face.obj"),
        &GenericOptions::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("/nonexistent/face.obj"), "{err}");
    let err = build(
        &canonical_face_path(),
        &GenericOptions {
            resolution: 0.0,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("resolution"), "{err}");
}

/// `facetwin model generic` finds the sample canonical face itself wherever it is run from (the
/// samples' folders, not a path relative to the working folder), and names a missing
/// `--canonical-face` file.
#[test]
fn the_command_finds_the_sample_face_from_any_folder() {
    let dir = std::env::temp_dir().join(format!("facetwin-generic-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_facetwin"))
            .current_dir(&dir)
            .args([
                "model",
                "generic",
                "--resolution",
                "0.35",
                "--out",
                "g.json",
                "--json",
            ])
            .args(extra)
            .output()
            .unwrap()
    };
    let found = run(&[]);
    assert!(
        found.status.success(),
        "{}",
        String::from_utf8_lossy(&found.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&found.stdout).unwrap();
    assert!(report["nodes"].as_u64().unwrap() > 0, "{report}");
    assert!(dir.join("g.json").is_file());
    let missing = run(&["--canonical-face", "nowhere/face.obj"]);
    assert!(!missing.status.success());
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(
        err.contains("nowhere/face.obj") && err.contains("no such file"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

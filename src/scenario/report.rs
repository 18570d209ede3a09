//! What a surgeon reads off a solved scenario: landmark displacements (mm) and the left-right
//! asymmetry of the lip commissures.

use std::collections::BTreeMap;

use glam::DVec3;
use serde::Serialize;

use super::build::BuiltScenario;
use super::threads::ThreadGeometry;
use crate::fem::element::truss;
use crate::fem::problem::Problem;
use crate::fem::Solution;
use crate::mesh::face_model::FaceModel;
use crate::mesh::Vec3;

/// A landmark's displacement.
#[derive(Clone, Debug, Serialize)]
pub struct LandmarkDisplacement {
    /// mm, model frame.
    pub displacement: Vec3,
    /// Its length (mm).
    pub norm: f64,
}

/// The lip commissures (cheilion left and right) compared.
#[derive(Clone, Debug, Serialize)]
pub struct Asymmetry {
    /// Height of the left commissure above the right one, at rest (mm; the model's y is up).
    pub rest_height_difference_mm: f64,
    /// The same after the scenario (mm).
    pub height_difference_mm: f64,
    /// Length of the difference between the left displacement and the mirrored right one (mm):
    /// zero for a symmetric response.
    pub mirrored_displacement_difference_mm: f64,
}

/// A thread after the solve.
#[derive(Clone, Debug, Serialize)]
pub struct ThreadReport {
    pub name: String,
    /// Displacement of each cone (mm).
    pub cone_displacement_mm: Vec<f64>,
    /// Tension of the wire between each cone and the next (N), first cone first; 0 where the
    /// wire is slack (it carries no compression). The last segment carries the pull less what
    /// the uppermost cone hands to the tissue.
    pub wire_tension_n: Vec<f64>,
}

/// The report of one solved state.
#[derive(Clone, Debug, Serialize)]
pub struct ScenarioReport {
    pub landmarks: BTreeMap<String, LandmarkDisplacement>,
    pub commissures: Option<Asymmetry>,
    pub threads: Vec<ThreadReport>,
    /// Largest displacement over the skin nodes (mm).
    pub max_skin_displacement_mm: f64,
}

/// Reads the report off a solution.
pub fn report(model: &FaceModel, built: &BuiltScenario, solution: &Solution) -> ScenarioReport {
    let u = |n: u32| DVec3::from_array(solution.displacement[n as usize]);
    let landmarks = built
        .landmarks
        .iter()
        .map(|(name, &n)| {
            let d = u(n);
            (
                name.clone(),
                LandmarkDisplacement {
                    displacement: d.to_array(),
                    norm: d.length(),
                },
            )
        })
        .collect();
    let commissures = match (
        built.landmarks.get("cheilion_left"),
        built.landmarks.get("cheilion_right"),
    ) {
        (Some(&l), Some(&r)) => Some(asymmetry(model, l, r, u(l), u(r))),
        _ => None,
    };
    let threads = built
        .threads
        .iter()
        .map(|t| ThreadReport {
            name: t.name.clone(),
            cone_displacement_mm: t.cone_nodes.iter().map(|&n| u(n).length()).collect(),
            wire_tension_n: wire_tensions(t, &built.problem, &u),
        })
        .collect();
    let max_skin_displacement_mm = built
        .skin_nodes
        .iter()
        .map(|&n| u(n).length())
        .fold(0.0, f64::max);
    ScenarioReport {
        landmarks,
        commissures,
        threads,
        max_skin_displacement_mm,
    }
}

/// The tension of each wire segment of `thread` (N), from the cable element itself.
fn wire_tensions(
    thread: &ThreadGeometry,
    problem: &Problem,
    u: &impl Fn(u32) -> DVec3,
) -> Vec<f64> {
    thread
        .wire
        .iter()
        .map(|t| {
            let x = t.nodes.map(|n| problem.mesh.positions[n as usize]);
            let d = t.nodes.map(|n| u(n).to_array());
            let nlgeom = problem.step.nlgeom;
            truss::axial_force(x, d, t.area, t.modulus, t.tension_only, nlgeom).unwrap_or(0.0)
        })
        .collect()
}

fn asymmetry(model: &FaceModel, left: u32, right: u32, ul: DVec3, ur: DVec3) -> Asymmetry {
    let pl = DVec3::from_array(model.mesh.positions[left as usize]);
    let pr = DVec3::from_array(model.mesh.positions[right as usize]);
    // The model's x runs toward the subject's left: mirroring flips x.
    let mirrored_right = DVec3::new(-ur.x, ur.y, ur.z);
    Asymmetry {
        rest_height_difference_mm: pl.y - pr.y,
        height_difference_mm: (pl.y + ul.y) - (pr.y + ur.y),
        mirrored_displacement_difference_mm: (ul - mirrored_right).length(),
    }
}

//! Barbed tensor threads in the hypodermis: where their cones sit, how the cones hold the tissue
//! and how the wire pulls them.
//!
//! Each cone is a rigid barb: a new node tied to the tissue by a multi-point constraint, its
//! displacement the mean displacement of the tissue the barb engages (a cylinder of the cone's
//! `engagement_radius` around it, sampled finely and each point interpolated by the shape
//! functions of the element that contains it): a distributing coupling, which spreads the pull
//! over that tissue as the constraint's transpose. The wire is a
//! chain of tension-only trusses from cone to cone; the pull acts on the uppermost cone, along the
//! wire towards the anchor, because the wire beyond it runs freely to the anchor.

use std::f64::consts::PI;

use super::file::{Cone, Thread};
use super::locate::{ElementLocator, Location};
use super::skin::SkinNormals;
use crate::fem::problem::{DofTerm, LinearConstraint, NodalForce, Truss};
use glam::DVec3;

use crate::mesh::Vec3;
use crate::{Error, Result};

/// Points sampled around each cone's axis on its base and top rings.
const RING_POINTS: usize = 4;
/// Step of the inward march that finds the hypodermis under a skin point (mm).
const DEPTH_STEP: f64 = 0.1;
/// How deep the march looks for the hypodermis (mm).
const MAX_DEPTH: f64 = 40.0;

/// Where a thread ended up.
#[derive(Clone, Debug)]
pub struct ThreadGeometry {
    pub name: String,
    /// Cone centres (mm).
    pub cones: Vec<Vec3>,
    /// The node added for each cone.
    pub cone_nodes: Vec<u32>,
    /// The wire from the first cone to its upper extremity (mm), for drawing.
    pub path: Vec<Vec3>,
    /// Unit direction of the pull at the uppermost cone.
    pub pull_direction: Vec3,
    /// The wire's trusses, from cone to cone (also in the problem's trusses).
    pub wire: Vec<Truss>,
}

/// The mechanical pieces a thread adds to a problem.
pub struct ThreadParts {
    pub geometry: ThreadGeometry,
    pub constraints: Vec<LinearConstraint>,
    pub force: Vec<NodalForce>,
}

/// The tissue a thread is laid in.
pub struct Tissue<'a> {
    pub locator: &'a ElementLocator<'a>,
    /// Layer name of every element (`None` outside every layer).
    pub element_layer: &'a [Option<&'a str>],
    pub skin: &'a SkinNormals,
}

impl Tissue<'_> {
    fn layer_at(&self, p: DVec3) -> Option<(Location, &str)> {
        let location = self.locator.locate(p.to_array())?;
        let layer = self.element_layer[location.element as usize].unwrap_or("no layer");
        Some((location, layer))
    }

    /// The point in the middle of the hypodermis under the skin point nearest to `p`, or at
    /// `depth` below it.
    fn under_skin(&self, p: DVec3, depth: Option<f64>, what: &str) -> Result<DVec3> {
        let (skin_point, inward) = self.skin.project(p);
        if let Some(depth) = depth {
            let q = skin_point + inward * depth;
            return match self.layer_at(q) {
                Some((_, "hypodermis")) => Ok(q),
                Some((loc, layer)) => Err(Error::Invalid(format!(
                    "{what} at {} ({depth} mm below the skin) lies in element {} of the {layer}, not in the hypodermis: change the depth or the position",
                    fmt_point(q),
                    loc.element + 1
                ))),
                None => Err(Error::Invalid(format!(
                    "{what} at {} ({depth} mm below the skin) lies outside the mesh",
                    fmt_point(q)
                ))),
            };
        }
        let mut run: Option<(f64, f64)> = None;
        let mut seen = Vec::new();
        let steps = (MAX_DEPTH / DEPTH_STEP) as usize;
        for k in 1..=steps {
            let d = k as f64 * DEPTH_STEP;
            let layer = self.layer_at(skin_point + inward * d).map(|(_, l)| l);
            let name = layer.unwrap_or("outside the mesh");
            if seen.last() != Some(&name) {
                seen.push(name);
            }
            match (layer, run) {
                (Some("hypodermis"), None) => run = Some((d, d)),
                (Some("hypodermis"), Some((a, _))) => run = Some((a, d)),
                (_, Some(_)) => break,
                _ => {}
            }
        }
        let (a, b) = run.ok_or_else(|| {
            Error::Invalid(format!(
                "{what} near {}: no hypodermis under the skin there (going inwards: {}); move the thread",
                fmt_point(skin_point),
                seen.join(", ")
            ))
        })?;
        Ok(skin_point + inward * (0.5 * (a + b)))
    }
}

/// Lays `thread` from `first` towards `toward` and makes its constraints, wire and pull.
/// `next_node` is the index the first cone node will get; cone nodes are numbered on from it.
pub fn lay_thread(
    thread: &Thread,
    first: Vec3,
    toward: Vec3,
    tissue: &Tissue,
    next_node: u32,
) -> Result<ThreadParts> {
    let (first, toward) = (DVec3::from_array(first), DVec3::from_array(toward));
    let direction = (toward - first).try_normalize().ok_or_else(|| {
        Error::Invalid(format!(
            "thread {}: its first cone and the point it runs toward coincide",
            thread.name
        ))
    })?;
    let mut cones = Vec::with_capacity(thread.cones);
    for i in 0..thread.cones {
        let nominal = first + direction * (thread.cone_spacing * i as f64);
        let what = format!("thread {} cone {}", thread.name, i + 1);
        cones.push(tissue.under_skin(nominal, thread.depth, &what)?);
    }
    let extremity = first + direction * thread.length;
    let last = *cones.last().expect("at least one cone");
    let pull_direction = (extremity - last)
        .try_normalize()
        .filter(|_| (extremity - last).length() > 1.0)
        .unwrap_or(direction);
    let mut constraints = Vec::new();
    let mut cone_nodes = Vec::new();
    for (i, &centre) in cones.iter().enumerate() {
        let axis = cone_axis(&cones, i, pull_direction);
        let weights = cone_weights(thread, i, centre, axis, tissue)?;
        let node = next_node + i as u32;
        cone_nodes.push(node);
        constraints.extend(tie(node, &weights));
    }
    let area = PI * thread.wire.diameter * thread.wire.diameter / 4.0;
    let trusses: Vec<Truss> = cone_nodes
        .windows(2)
        .map(|w| Truss {
            nodes: [w[0], w[1]],
            area,
            modulus: thread.wire.modulus,
            tension_only: true,
        })
        .collect();
    let pull = pull_direction * thread.force;
    let force = (0..3)
        .map(|k| NodalForce {
            node: *cone_nodes.last().expect("a cone"),
            dof: k as u8,
            value: pull[k],
        })
        .collect();
    let mut path: Vec<Vec3> = cones.iter().map(|c| c.to_array()).collect();
    path.push(extremity.to_array());
    Ok(ThreadParts {
        geometry: ThreadGeometry {
            name: thread.name.clone(),
            cones: cones.iter().map(|c| c.to_array()).collect(),
            cone_nodes,
            path,
            pull_direction: pull_direction.to_array(),
            wire: trusses,
        },
        constraints,
        force,
    })
}

/// The wire direction at cone `i` (its axis).
fn cone_axis(cones: &[DVec3], i: usize, fallback: DVec3) -> DVec3 {
    let n = cones.len();
    if n < 2 {
        return fallback;
    }
    let (a, b) = if i + 1 < n {
        (cones[i], cones[i + 1])
    } else {
        (cones[i - 1], cones[i])
    };
    (b - a).try_normalize().unwrap_or(fallback)
}

/// The weights that tie cone `i` to the tissue: the cone itself must lie in the hypodermis, and
/// its node moves with the mean displacement of the tissue it engages (see
/// [`engagement_points`]), each point interpolated by the shape functions of its element.
fn cone_weights(
    thread: &Thread,
    i: usize,
    centre: DVec3,
    axis: DVec3,
    tissue: &Tissue,
) -> Result<Vec<(u32, f64)>> {
    for (k, &p) in cone_points(centre, axis, &thread.cone).iter().enumerate() {
        let what = format!("thread {} cone {} (point {})", thread.name, i + 1, k + 1);
        check_in_hypodermis(p, &what, tissue)?;
    }
    let samples = engagement_points(centre, axis, &thread.cone);
    let total: f64 = samples.iter().map(|(_, v)| v).sum();
    let mut weights: Vec<(u32, f64)> = Vec::new();
    let mut held = 0.0;
    for &(p, volume) in &samples {
        // Points outside the mesh (past the skin) or in no soft-tissue layer hold nothing.
        let Some((location, _)) = tissue.layer_at(p) else {
            continue;
        };
        held += volume;
        for (node, w) in location.weights {
            match weights.iter_mut().find(|(n, _)| *n == node) {
                Some(entry) => entry.1 += volume * w,
                None => weights.push((node, volume * w)),
            }
        }
    }
    if held < 0.5 * total {
        return Err(Error::Invalid(format!(
            "thread {} cone {} at {}: less than half of the tissue its barb engages ({} mm around it) lies inside the mesh; move the thread deeper or away from the edge",
            thread.name,
            i + 1,
            fmt_point(centre),
            thread.cone.engagement_radius
        )));
    }
    weights.iter_mut().for_each(|(_, w)| *w /= held);
    weights.retain(|(_, w)| w.abs() > 1e-14);
    Ok(weights)
}

fn check_in_hypodermis(p: DVec3, what: &str, tissue: &Tissue) -> Result<()> {
    let (location, layer) = tissue.layer_at(p).ok_or_else(|| {
        Error::Invalid(format!(
            "{what} at {} lies outside the mesh; move the thread",
            fmt_point(p)
        ))
    })?;
    if layer != "hypodermis" {
        return Err(Error::Invalid(format!(
            "{what} at {} lies in element {} of the {layer}, not in the hypodermis; move the thread or set its depth",
            fmt_point(p),
            location.element + 1
        )));
    }
    Ok(())
}

/// Largest spacing (mm) of the points that sample the engaged tissue: well below the element
/// size, so that the tie is a property of the tissue volume, not of the mesh.
const ENGAGEMENT_SAMPLE_SPACING: f64 = 0.4;

/// Points and their volumes (mm³) filling the cylinder of the cone's engagement radius and the
/// cone's height, coaxial with it: a midpoint rule in (r, angle, z), so the volumes add up to
/// the cylinder's volume.
fn engagement_points(centre: DVec3, axis: DVec3, cone: &Cone) -> Vec<(DVec3, f64)> {
    let (e1, e2) = perpendicular_pair(axis);
    let radius = cone.engagement_radius.max(0.5 * cone.base_diameter);
    let rings = (radius / ENGAGEMENT_SAMPLE_SPACING).ceil().max(1.0) as usize;
    let levels = (cone.height / ENGAGEMENT_SAMPLE_SPACING).ceil().max(1.0) as usize;
    let (dr, dz) = (radius / rings as f64, cone.height / levels as f64);
    let mut points = Vec::new();
    for j in 0..rings {
        let r = (j as f64 + 0.5) * dr;
        let sectors = ((2.0 * PI * r / ENGAGEMENT_SAMPLE_SPACING).ceil() as usize).max(3);
        let dt = 2.0 * PI / sectors as f64;
        for k in 0..sectors {
            let t = (k as f64 + 0.5) * dt;
            let radial = (e1 * t.cos() + e2 * t.sin()) * r;
            for l in 0..levels {
                let z = -0.5 * cone.height + (l as f64 + 0.5) * dz;
                points.push((centre + radial + axis * z, r * dr * dt * dz));
            }
        }
    }
    points
}

/// Sample points of a cone centred at `centre` with its axis along `axis`: the centre, the
/// centres of its top and base and `RING_POINTS` points on each ring.
fn cone_points(centre: DVec3, axis: DVec3, cone: &Cone) -> Vec<DVec3> {
    let (e1, e2) = perpendicular_pair(axis);
    let top_centre = centre - axis * (0.5 * cone.height);
    let base_centre = centre + axis * (0.5 * cone.height);
    let mut points = vec![centre, top_centre, base_centre];
    for (c, d) in [
        (top_centre, cone.top_diameter),
        (base_centre, cone.base_diameter),
    ] {
        for k in 0..RING_POINTS {
            let t = 2.0 * PI * k as f64 / RING_POINTS as f64;
            points.push(c + (e1 * t.cos() + e2 * t.sin()) * (0.5 * d));
        }
    }
    points
}

/// Three constraints tying every component of `node` to the weighted tissue nodes.
fn tie(node: u32, weights: &[(u32, f64)]) -> Vec<LinearConstraint> {
    (0..3u8)
        .map(|dof| {
            let mut terms = vec![DofTerm {
                node,
                dof,
                coefficient: 1.0,
            }];
            terms.extend(weights.iter().map(|&(n, w)| DofTerm {
                node: n,
                dof,
                coefficient: -w,
            }));
            LinearConstraint { terms, rhs: 0.0 }
        })
        .collect()
}

fn perpendicular_pair(axis: DVec3) -> (DVec3, DVec3) {
    let e1 = axis.any_orthonormal_vector();
    (e1, axis.cross(e1))
}

fn fmt_point(p: DVec3) -> String {
    format!("({:.1}, {:.1}, {:.1}) mm", p.x, p.y, p.z)
}

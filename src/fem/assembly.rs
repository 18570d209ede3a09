//! Assembly of the reduced system: element forces and tangents scattered through the DOF map
//! straight into the reduced residual and the upper triangle of the reduced tangent.
//!
//! Elements are coloured so that no two elements of one colour share a reduced unknown; each
//! colour is then assembled in parallel with rayon, writing without locks.

use std::sync::Arc;

use rayon::prelude::*;

use super::constraints::DofMap;
use super::element::{
    self, truss, Constitutive, ElementGeometry, ElementOutput, TangentTreatment,
    VolumetricTreatment, Want, MAX_DOFS,
};
use super::linear::SparsePattern;
use super::material::{Hyperelastic, MaterialPoint};
use super::problem::{Problem, Truss};
use super::SolveError;

/// One solid element ready for evaluation.
pub struct SolidElement {
    pub geometry: ElementGeometry,
    pub nodes: [u32; element::MAX_NODES],
    pub material: u32,
    pub point: MaterialPoint,
    /// Positions of `(local row, local col)` in the tangent values, `u32::MAX` where the pair
    /// does not go to the upper triangle; empty when a DOF has several terms (slaves).
    plan: Vec<u32>,
}

/// The discretised model: elements, DOF map, pattern and loads.
pub struct Model {
    pub map: DofMap,
    pub solids: Vec<SolidElement>,
    pub trusses: Vec<Truss>,
    pub materials: Vec<Arc<dyn Hyperelastic>>,
    pub positions: Vec<[f64; 3]>,
    pub pattern: SparsePattern,
    pub colours: Vec<Vec<u32>>,
    /// `T^T f_ext` at full load (N).
    pub external: Vec<f64>,
    pub nlgeom: bool,
    pub treatment: VolumetricTreatment,
    pub tangent: TangentTreatment,
    pub element_ids: Vec<u64>,
}

/// An element turned inside out: its index and the Jacobian found.
#[derive(Clone, Copy, Debug)]
pub struct Inversion {
    pub element: usize,
    pub jacobian: f64,
}

impl Model {
    /// Builds the model; `materials[k]` is the law of `problem.materials[k]`.
    pub fn new(
        problem: &Problem,
        materials: Vec<Arc<dyn Hyperelastic>>,
        treatment: VolumetricTreatment,
    ) -> Result<Self, SolveError> {
        let map = DofMap::new(problem)?;
        let element_material = element_materials(problem)?;
        let mesh = &problem.mesh;
        if !problem.fibres.is_empty() && problem.fibres.len() != mesh.element_count() {
            return Err(SolveError::Input(format!(
                "{} fibre directions given for {} elements",
                problem.fibres.len(),
                mesh.element_count()
            )));
        }
        if !problem.activation.is_empty() && problem.activation.len() != mesh.element_count() {
            return Err(SolveError::Input(format!(
                "{} activations given for {} elements",
                problem.activation.len(),
                mesh.element_count()
            )));
        }
        let mut solids = Vec::with_capacity(mesh.element_count());
        for (e, el) in mesh.elements.iter().enumerate() {
            if let Some(&bad) = el
                .node_slice()
                .iter()
                .find(|&&n| n as usize >= mesh.node_count())
            {
                return Err(SolveError::Input(format!(
                    "element {} refers to node index {bad}, but the mesh has {} nodes",
                    element_id(problem, e),
                    mesh.node_count()
                )));
            }
            let geometry = ElementGeometry::new(el, &mesh.positions).map_err(|p| {
                SolveError::Input(format!(
                    "element {}: the reference Jacobian is not positive at integration point {} (nodes in the wrong order or a degenerate element)",
                    element_id(problem, e),
                    p + 1
                ))
            })?;
            let fibre = problem.fibres.get(e).map(|f| nalgebra::Vector3::from(*f));
            let point = MaterialPoint {
                fibre,
                activation: problem.activation.get(e).copied().unwrap_or(0.0),
            };
            solids.push(SolidElement {
                geometry,
                nodes: el.nodes,
                material: element_material[e],
                point,
                plan: Vec::new(),
            });
        }
        let pattern = build_pattern(&map, &solids, &problem.trusses);
        // A plan per element whose unknowns each map to at most one reduced unknown: all but
        // the few elements a multi-point constraint (a thread's cone) ties to others, which
        // keep the general scatter. (With one plan for all or none, a single thread left
        // every element on the binary searches: a tenth of a scenario solve.)
        solids.par_iter_mut().for_each(|s| {
            let nodes = &s.nodes[..s.geometry.node_count];
            let simple = nodes
                .iter()
                .all(|&n| (0..3).all(|i| map.terms(3 * n as usize + i).len() <= 1));
            if simple {
                s.plan = scatter_plan(&map, &pattern, s);
            }
        });
        let colours = colour(&map, &solids);
        let external = external_forces(problem, &map, &solids, &element_material)?;
        Ok(Model {
            map,
            solids,
            trusses: problem.trusses.clone(),
            materials,
            positions: mesh.positions.clone(),
            pattern,
            colours,
            external,
            nlgeom: problem.step.nlgeom,
            treatment,
            tangent: TangentTreatment::Exact,
            element_ids: mesh.element_ids.clone(),
        })
    }

    /// Takes the loads of `problem` (forces, gravity, prescribed displacements, muscle
    /// activations, fibres, truss properties, materials) while keeping the DOF map's structure,
    /// the element geometry, the sparsity pattern and the colouring: for a sweep over one input,
    /// whose problems differ in their loads only. `Err` says what differs in structure (then
    /// build a new model).
    pub fn reload(
        &mut self,
        problem: &Problem,
        materials: Vec<Arc<dyn Hyperelastic>>,
    ) -> Result<(), String> {
        let mesh = &problem.mesh;
        if mesh.positions != self.positions {
            return Err("the node positions differ".into());
        }
        let same_elements = mesh.elements.len() == self.solids.len()
            && mesh
                .elements
                .iter()
                .zip(&self.solids)
                .all(|(e, s)| e.nodes == s.nodes);
        if !same_elements {
            return Err("the elements differ".into());
        }
        let same_trusses = problem.trusses.len() == self.trusses.len()
            && problem
                .trusses
                .iter()
                .zip(&self.trusses)
                .all(|(a, b)| a.nodes == b.nodes);
        if !same_trusses {
            return Err("the trusses differ".into());
        }
        let per_element = |len: usize| len == 0 || len == mesh.element_count();
        if !per_element(problem.fibres.len()) || !per_element(problem.activation.len()) {
            return Err("the fibres or activations are not one per element".into());
        }
        let map = DofMap::new(problem).map_err(|e| e.to_string())?;
        if !self.map.same_structure(&map) {
            return Err("the constraints or the fixed degrees of freedom differ".into());
        }
        let element_material = element_materials(problem).map_err(|e| e.to_string())?;
        if materials.len() != problem.materials.len() {
            return Err("the number of material laws differs".into());
        }
        for (e, solid) in self.solids.iter_mut().enumerate() {
            solid.material = element_material[e];
            solid.point = MaterialPoint {
                fibre: problem.fibres.get(e).map(|f| nalgebra::Vector3::from(*f)),
                activation: problem.activation.get(e).copied().unwrap_or(0.0),
            };
        }
        self.map.take_prescribed_values(map);
        self.external = external_forces(problem, &self.map, &self.solids, &element_material)
            .map_err(|e| e.to_string())?;
        self.materials = materials;
        self.trusses = problem.trusses.clone();
        self.nlgeom = problem.step.nlgeom;
        Ok(())
    }

    /// The number of reduced unknowns.
    pub fn unknowns(&self) -> usize {
        self.map.free_count
    }

    pub fn law(&self, s: &SolidElement) -> Constitutive<'_> {
        let material = &*self.materials[s.material as usize];
        if self.nlgeom {
            Constitutive::Finite {
                material,
                point: s.point,
            }
        } else {
            let (shear, bulk) = material.small_strain_moduli();
            Constitutive::SmallStrain { shear, bulk }
        }
    }

    /// Internal energy, `T^T f_int` into `residual` (overwritten) and, with `tangent`, the
    /// reduced tangent's upper values (overwritten). `u` is the full nodal displacement.
    pub fn assemble(
        &self,
        u: &[[f64; 3]],
        want: Want,
        treatment: TangentTreatment,
        residual: &mut [f64],
        mut tangent: Option<&mut [f64]>,
    ) -> Result<f64, Inversion> {
        residual.fill(0.0);
        if let Some(t) = tangent.as_deref_mut() {
            t.fill(0.0);
        }
        let res = SyncPtr(residual.as_mut_ptr());
        let tan = tangent.map(|t| SyncPtr(t.as_mut_ptr()));
        let mut energy = 0.0;
        for colour in &self.colours {
            let result: Result<f64, Inversion> = colour
                .par_iter()
                .map_init(ElementOutput::default, |out, &e| {
                    let s = &self.solids[e as usize];
                    let n = s.geometry.node_count;
                    let local: [[f64; 3]; element::MAX_NODES] = std::array::from_fn(|a| {
                        if a < n {
                            u[s.nodes[a] as usize]
                        } else {
                            [0.0; 3]
                        }
                    });
                    element::evaluate_solid(
                        &s.geometry,
                        &self.law(s),
                        self.treatment,
                        &local[..n],
                        want,
                        out,
                    )
                    .map_err(|inv| Inversion {
                        element: e as usize,
                        jacobian: inv.jacobian,
                    })?;
                    if want == Want::ForceTangent && treatment == TangentTreatment::Projected {
                        element::definite::project_semidefinite(&mut out.stiffness, 3 * n);
                    }
                    // SAFETY: elements of one colour share no reduced unknown, so these writes
                    // never alias between threads; all indices come from the DOF map.
                    unsafe { self.scatter_solid(s, out, want, res, tan) };
                    Ok(out.energy)
                })
                .try_reduce(|| 0.0, |a, b| Ok(a + b));
            energy += result?;
        }
        energy += self.assemble_trusses(u, residual, tan);
        Ok(energy)
    }

    /// Writes one element's force (and tangent) into the reduced arrays.
    ///
    /// # Safety
    /// No other thread may write the reduced unknowns of this element at the same time.
    unsafe fn scatter_solid(
        &self,
        s: &SolidElement,
        out: &ElementOutput,
        want: Want,
        res: SyncPtr,
        tan: Option<SyncPtr>,
    ) {
        let n = s.geometry.node_count;
        let nd = 3 * n;
        for p in 0..nd {
            let d = 3 * s.nodes[p / 3] as usize + p % 3;
            for &(r, w) in self.map.terms(d) {
                *res.0.add(r as usize) += w * out.force[p];
            }
        }
        let (Some(tan), true) = (tan, want == Want::ForceTangent) else {
            return;
        };
        if !s.plan.is_empty() {
            for p in 0..nd {
                let row = &out.stiffness[p * MAX_DOFS..p * MAX_DOFS + nd];
                let plan = &s.plan[p * nd..(p + 1) * nd];
                for (k, &pos) in row.iter().zip(plan) {
                    if pos != u32::MAX {
                        *tan.0.add(pos as usize) += k;
                    }
                }
            }
            return;
        }
        for p in 0..nd {
            let dp = 3 * s.nodes[p / 3] as usize + p % 3;
            for q in 0..nd {
                let dq = 3 * s.nodes[q / 3] as usize + q % 3;
                let k = out.stiffness[p * MAX_DOFS + q];
                for &(rp, wp) in self.map.terms(dp) {
                    for &(rq, wq) in self.map.terms(dq) {
                        if rp <= rq {
                            let pos = self.pattern.position(rp as usize, rq as usize);
                            *tan.0.add(pos) += wp * wq * k;
                        }
                    }
                }
            }
        }
    }

    fn assemble_trusses(&self, u: &[[f64; 3]], residual: &mut [f64], tan: Option<SyncPtr>) -> f64 {
        let mut energy = 0.0;
        for t in &self.trusses {
            let [a, b] = t.nodes.map(|n| n as usize);
            let Some((e, force, k)) = truss::evaluate(
                [self.positions[a], self.positions[b]],
                [u[a], u[b]],
                t.area,
                t.modulus,
                t.tension_only,
                self.nlgeom,
            ) else {
                continue;
            };
            energy += e;
            let dofs: [usize; 6] = std::array::from_fn(|p| 3 * t.nodes[p / 3] as usize + p % 3);
            for p in 0..6 {
                self.map.scatter(dofs[p], force[p], residual);
            }
            if let Some(tan) = tan {
                for p in 0..6 {
                    for q in 0..6 {
                        for &(rp, wp) in self.map.terms(dofs[p]) {
                            for &(rq, wq) in self.map.terms(dofs[q]) {
                                if rp <= rq {
                                    let pos = self.pattern.position(rp as usize, rq as usize);
                                    // SAFETY: trusses are assembled serially after the solids.
                                    unsafe { *tan.0.add(pos) += wp * wq * k[p * 6 + q] };
                                }
                            }
                        }
                    }
                }
            }
        }
        energy
    }

    /// The smallest Jacobian per solid element at displacement `u` (for output).
    pub fn min_jacobians(&self, u: &[[f64; 3]]) -> Vec<f64> {
        self.solids
            .par_iter()
            .map(|s| {
                let n = s.geometry.node_count;
                let local: Vec<[f64; 3]> = s.nodes[..n].iter().map(|&k| u[k as usize]).collect();
                element::min_jacobian(&s.geometry, &local)
            })
            .collect()
    }
}

#[derive(Clone, Copy)]
struct SyncPtr(*mut f64);
// SAFETY: used only for colour-disjoint writes (see `Model::assemble`).
unsafe impl Send for SyncPtr {}
unsafe impl Sync for SyncPtr {}

/// The external id of element index `e`.
pub fn element_id(problem: &Problem, e: usize) -> u64 {
    problem
        .mesh
        .element_ids
        .get(e)
        .copied()
        .unwrap_or(e as u64 + 1)
}

/// The material index of every element from the sections; every element needs exactly one.
fn element_materials(problem: &Problem) -> Result<Vec<u32>, SolveError> {
    let mut material = vec![u32::MAX; problem.mesh.element_count()];
    for section in &problem.sections {
        let m = problem
            .materials
            .iter()
            .position(|m| m.name.eq_ignore_ascii_case(&section.material))
            .ok_or_else(|| {
                SolveError::Input(format!(
                    "section on element set '{}' uses material '{}', which is not defined",
                    section.element_set, section.material
                ))
            })?;
        let set = problem
            .mesh
            .element_set(&section.element_set)
            .map_err(|e| SolveError::Input(format!("section: {e}")))?;
        for &e in set {
            let slot = material.get_mut(e as usize).ok_or_else(|| {
                SolveError::Input(format!(
                    "element set '{}' refers to element index {e} beyond the mesh",
                    section.element_set
                ))
            })?;
            if *slot != u32::MAX && *slot != m as u32 {
                return Err(SolveError::Input(format!(
                    "element {} is in two sections with different materials",
                    element_id(problem, e as usize)
                )));
            }
            *slot = m as u32;
        }
    }
    if let Some(e) = material.iter().position(|&m| m == u32::MAX) {
        return Err(SolveError::Input(format!(
            "element {} has no section (material); add it to an element set with a *SOLID SECTION",
            element_id(problem, e)
        )));
    }
    Ok(material)
}

/// The reduced unknowns an element touches, sorted.
fn element_unknowns(map: &DofMap, nodes: &[u32]) -> Vec<u32> {
    let mut u: Vec<u32> = nodes
        .iter()
        .flat_map(|&n| (0..3).map(move |i| 3 * n as usize + i))
        .flat_map(|d| map.terms(d).iter().map(|t| t.0))
        .collect();
    u.sort_unstable();
    u.dedup();
    u
}

fn build_pattern(map: &DofMap, solids: &[SolidElement], trusses: &[Truss]) -> SparsePattern {
    let groups: Vec<Vec<u32>> = solids
        .par_iter()
        .map(|s| element_unknowns(map, &s.nodes[..s.geometry.node_count]))
        .chain(trusses.par_iter().map(|t| element_unknowns(map, &t.nodes)))
        .collect();
    let mut pattern = SparsePattern::from_groups(map.free_count, groups.iter().map(Vec::as_slice));
    // Every unknown gets a diagonal entry, so the factorization can name the ones nothing holds.
    let missing: Vec<u32> = (0..map.free_count)
        .filter(|&c| {
            let rows = &pattern.row_idx[pattern.col_ptr[c]..pattern.col_ptr[c + 1]];
            rows.last() != Some(&c)
        })
        .map(|c| c as u32)
        .collect();
    if !missing.is_empty() {
        let singles: Vec<[u32; 1]> = missing.iter().map(|&c| [c]).collect();
        pattern = SparsePattern::from_groups(
            map.free_count,
            groups
                .iter()
                .map(Vec::as_slice)
                .chain(singles.iter().map(|s| &s[..])),
        );
    }
    pattern
}

fn scatter_plan(map: &DofMap, pattern: &SparsePattern, s: &SolidElement) -> Vec<u32> {
    let nd = 3 * s.geometry.node_count;
    let reduced: Vec<Option<u32>> = (0..nd)
        .map(|p| {
            let d = 3 * s.nodes[p / 3] as usize + p % 3;
            map.terms(d).first().map(|t| t.0)
        })
        .collect();
    let mut plan = vec![u32::MAX; nd * nd];
    for p in 0..nd {
        for q in 0..nd {
            if let (Some(rp), Some(rq)) = (reduced[p], reduced[q]) {
                if rp <= rq {
                    plan[p * nd + q] = pattern.position(rp as usize, rq as usize) as u32;
                }
            }
        }
    }
    plan
}

/// Greedy colouring: no two elements of a colour share a reduced unknown.
fn colour(map: &DofMap, solids: &[SolidElement]) -> Vec<Vec<u32>> {
    let mut used: Vec<u64> = vec![0; map.free_count];
    let mut colours: Vec<Vec<u32>> = Vec::new();
    let mut overflow = Vec::new();
    for (e, s) in solids.iter().enumerate() {
        let unknowns = element_unknowns(map, &s.nodes[..s.geometry.node_count]);
        let taken = unknowns.iter().fold(0u64, |m, &r| m | used[r as usize]);
        let c = (!taken).trailing_zeros() as usize;
        if c >= 64 {
            overflow.push(e as u32);
            continue;
        }
        for &r in &unknowns {
            used[r as usize] |= 1 << c;
        }
        if colours.len() <= c {
            colours.resize(c + 1, Vec::new());
        }
        colours[c].push(e as u32);
    }
    // Elements that found no colour among 64 are assembled one per colour (serially).
    colours.extend(overflow.into_iter().map(|e| vec![e]));
    colours
}

/// `T^T f_ext` at full load: nodal forces plus consistent body forces `int N rho a dV`.
fn external_forces(
    problem: &Problem,
    map: &DofMap,
    solids: &[SolidElement],
    element_material: &[u32],
) -> Result<Vec<f64>, SolveError> {
    let mut full = vec![0.0; 3 * map.node_count];
    for f in &problem.forces {
        full[3 * f.node as usize + f.dof as usize] += f.value;
    }
    for load in &problem.body_loads {
        let set = problem
            .mesh
            .element_set(&load.element_set)
            .map_err(|e| SolveError::Input(format!("body load: {e}")))?;
        for &e in set {
            let s = &solids[e as usize];
            let density = problem.materials[element_material[e as usize] as usize].density;
            for p in 0..s.geometry.point_count {
                let w = s.geometry.weight[p] * density;
                for (a, &na) in s.geometry.point_shape(p).iter().enumerate() {
                    for i in 0..3 {
                        full[3 * s.nodes[a] as usize + i] += w * na * load.acceleration[i];
                    }
                }
            }
        }
    }
    let mut reduced = vec![0.0; map.free_count];
    for (d, &f) in full.iter().enumerate() {
        if f != 0.0 {
            map.scatter(d, f, &mut reduced);
        }
    }
    Ok(reduced)
}

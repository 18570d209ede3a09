//! The full-order snapshot source of training: real FE solves of a scenario (native only).
//!
//! [`ScenarioSnapshots`] wraps a [`Case`]: for given input values (dotted scenario names, e.g.
//! `thread1.force`) it sets them, builds and solves the scenario and returns the displacement of
//! every skin node (mm, x y z per skin vertex, in the order of the model's `skin_surface` node
//! set). Each solve starts from the nearest state solved so far (continuation, distance in inputs
//! scaled to [0, 1]); the hyperelastic problem has no history, so the start changes only the
//! Newton path, not the converged state.
//!
//! [`ScenarioSnapshots::surface`] gives the skin the ROM file carries: the skin nodes' rest
//! positions, the outer boundary faces of the mesh over them, the model's landmarks that lie on
//! the skin and the threads' rest paths.
//!
//! Every vector leaves here in the ROM's frame, patient RAS (x toward the patient's right, y
//! anterior, z superior; what the page's camera assumes): the model's own axes are read from its
//! `frame` description (the generic model's are x left, y up, z out of the face).

use std::time::Instant;

use super::format::{InputSpec, Provenance, Skin};
use super::train::SurfaceInfo;
use super::train_sweep::SweepSource;
use crate::fem::SolverOptions;
use crate::mesh::face_model::{FaceModel, ModelFrame};
use crate::register::surface::boundary_surface;
use crate::scenario::{build, predictor, Case, Converged, Scenario};
use crate::{Error, Result};

/// Full solves of one scenario over named inputs, with continuation from the nearest solve.
pub struct ScenarioSnapshots {
    case: Case,
    inputs: Vec<InputSpec>,
    options: SolverOptions,
    skin_nodes: Vec<u32>,
    /// For each model axis, the RAS axis it points along and the sign.
    to_ras: [(usize, f64); 3],
    /// Inputs scaled to [0, 1] and the node displacements (mm) solved there.
    solved: Vec<(Vec<f64>, Vec<[f64; 3]>)>,
    /// Wall time of each solve done here (s).
    pub solve_seconds: Vec<f64>,
    /// Wall time of each derivative (load sensitivity) solve done here (s).
    pub slope_seconds: Vec<f64>,
    /// Derivatives whose exact tangent was indefinite (solved by LDLT): their inputs.
    pub indefinite_slopes: Vec<f64>,
    /// Intermediate states solved on the way to a requested one (full solves too, not counted
    /// in `solve_seconds`' length; their time is in the requested solve's).
    pub continuation_states: usize,
}

/// The largest change of any input (scaled to its range) one continuation step of
/// [`ScenarioSnapshots::solve`] takes: a tenth of the range, 2 N of a thread's 0..20 N, about the
/// step over which the one-input sweep needs one or two factorizations per state.
pub const MAX_CONTINUATION_STEP: f64 = 0.1;

impl ScenarioSnapshots {
    /// Checks that every input names a number of the scenario and that its range is usable.
    pub fn new(case: Case, inputs: Vec<InputSpec>, options: SolverOptions) -> Result<Self> {
        for input in &inputs {
            case.scenario.get(&input.name)?;
            if !(input.min.is_finite() && input.max.is_finite() && input.min < input.max) {
                return Err(Error::Invalid(format!(
                    "input {}: range {}..{} is empty or not finite: give FROM < TO",
                    input.name, input.min, input.max
                )));
            }
        }
        let skin_nodes = case.model.mesh.node_set("skin_surface")?.to_vec();
        if skin_nodes.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: the model's node set skin_surface is empty: the ROM has no skin to carry",
                case.model_path.display()
            )));
        }
        let to_ras = ras_axes(&case.model.frame).ok_or_else(|| {
            Error::Invalid(format!(
                "{}: the model's frame (x: {}, y: {}, z: {}) does not say which way each axis points (left/right, anterior/posterior, superior/inferior), so the ROM cannot be written in patient RAS",
                case.model_path.display(),
                case.model.frame.x,
                case.model.frame.y,
                case.model.frame.z
            ))
        })?;
        Ok(ScenarioSnapshots {
            case,
            inputs,
            options,
            skin_nodes,
            to_ras,
            solved: Vec::new(),
            solve_seconds: Vec::new(),
            slope_seconds: Vec::new(),
            indefinite_slopes: Vec::new(),
            continuation_states: 0,
        })
    }

    pub fn case(&self) -> &Case {
        &self.case
    }

    pub fn inputs(&self) -> &[InputSpec] {
        &self.inputs
    }

    /// The skin, landmarks and threads that go into the ROM file.
    pub fn surface(&self) -> Result<SurfaceInfo> {
        let model = &self.case.model;
        let built = build::build(&self.case.scenario, model)?;
        let mut vertex_of = vec![u32::MAX; model.mesh.node_count()];
        for (v, &n) in self.skin_nodes.iter().enumerate() {
            vertex_of[n as usize] = v as u32;
        }
        let on_skin: Vec<bool> = vertex_of.iter().map(|&v| v != u32::MAX).collect();
        let triangles: Vec<[u32; 3]> = boundary_surface(&model.mesh, &on_skin)
            .into_iter()
            .map(|t| t.map(|n| vertex_of[n as usize]))
            .collect();
        if triangles.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: no boundary face of the mesh lies on the skin_surface nodes",
                self.case.model_path.display()
            )));
        }
        let (landmarks, landmark_vertices): (Vec<String>, Vec<u32>) = model
            .landmarks
            .iter()
            .filter(|(_, l)| on_skin.get(l.node as usize) == Some(&true))
            .map(|(name, l)| (name.clone(), vertex_of[l.node as usize]))
            .unzip();
        let skin = Skin {
            node_ids: self
                .skin_nodes
                .iter()
                .map(|&n| model.mesh.node_ids[n as usize])
                .collect(),
            positions: self
                .skin_nodes
                .iter()
                .map(|&n| self.ras(model.mesh.positions[n as usize]).map(|c| c as f32))
                .collect(),
            triangles,
            region_labels: vec![0; self.skin_nodes.len()],
            uvs: None,
            corner_uvs: None,
            texture_jpeg: None,
            landmark_vertices,
            thread_paths: built
                .threads
                .iter()
                .map(|t| {
                    t.path
                        .iter()
                        .map(|&p| self.ras(p).map(|c| c as f32))
                        .collect()
                })
                .collect(),
        };
        Ok(SurfaceInfo {
            skin,
            regions: vec!["skin".into()],
            landmarks,
            threads: built.threads.iter().map(|t| t.name.clone()).collect(),
        })
    }

    /// Solves the scenario at `x` (input units) and returns the skin displacement (mm).
    ///
    /// The solve starts from the nearest state solved so far. When that is farther than
    /// [`MAX_CONTINUATION_STEP`] in some input, the inputs move there along the straight line in
    /// even steps, each solved from the extrapolation of the states before it (the sweep's
    /// predictor), as a one-input sweep does: a large jump from the nearest state would fall
    /// back to load stepping from rest, many times slower. The intermediate states are kept as starts for
    /// later solves and counted in [`ScenarioSnapshots::continuation_states`].
    pub fn solve(&mut self, x: &[f64]) -> Result<Vec<f64>> {
        let unit = self.to_unit(x)?;
        let clock = Instant::now();
        let displacement = match self.nearest(&unit) {
            Some(i) => self.solve_along(i, &unit, x)?,
            None => self.solve_at(x, None)?,
        };
        self.solve_seconds.push(clock.elapsed().as_secs_f64());
        let values = self.skin_values(&displacement);
        self.solved.push((unit, displacement));
        Ok(values)
    }

    /// The derivatives of the skin displacement at `x` towards every input (mm per input unit,
    /// input after input, RAS), from one exact-tangent factorization at the state solved there
    /// (solved again, from the nearest held state, when this run has not solved it). Thread
    /// forces only.
    pub fn gradient(&mut self, x: &[f64]) -> Result<Vec<f64>> {
        let unit = self.to_unit(x)?;
        let held = self
            .solved
            .iter()
            .position(|(p, _)| p.iter().zip(&unit).all(|(a, b)| a.to_bits() == b.to_bits()));
        let index = match held {
            Some(i) => i,
            None => {
                self.solve(x)?;
                self.solved.len() - 1
            }
        };
        for (input, &value) in self.inputs.iter().zip(x) {
            self.case.scenario.set(&input.name, value)?;
        }
        let names: Vec<&str> = self.inputs.iter().map(|i| i.name.as_str()).collect();
        let state = &self.solved[index].1;
        let derivatives = self
            .case
            .force_sensitivities(&names, state, &self.options)
            .map_err(|e| Error::Invalid(format!("derivatives at {}: {e}", self.describe(x))))?;
        // (An indefinite exact tangent, solved by LDLT, still gives the derivatives.)
        if let Some(first) = derivatives.first() {
            self.slope_seconds.push(first.seconds);
        }
        Ok(derivatives
            .iter()
            .flat_map(|d| self.skin_values(&d.displacement))
            .collect())
    }

    /// Continuation from the solved state `from` to `x` (input units; `unit`, scaled to [0, 1]):
    /// the node displacements there (mm).
    fn solve_along(&mut self, from: usize, unit: &[f64], x: &[f64]) -> Result<Vec<[f64; 3]>> {
        let origin = self.solved[from].0.clone();
        let span = origin
            .iter()
            .zip(unit)
            .map(|(a, b)| (b - a).abs())
            .fold(0.0, f64::max);
        let steps = ((span / MAX_CONTINUATION_STEP).ceil() as usize).max(1);
        let fractions: Vec<f64> = (0..=steps).map(|k| k as f64 / steps as f64).collect();
        let mut history = predictor::History::new(&fractions);
        history.push(0.0, self.solved[from].1.clone());
        let mut values_before = self.in_input_units(&origin);
        let mut reached = Vec::new();
        for &t in &fractions[1..] {
            let point: Vec<f64> = origin
                .iter()
                .zip(unit)
                .map(|(a, b)| a + t * (b - a))
                .collect();
            let start = history.predict(t);
            // The requested point exactly, not as rounded through the line.
            let values = if t < 1.0 {
                self.in_input_units(&point)
            } else {
                x.to_vec()
            };
            let (_, before) = history.last().expect("pushed above");
            let before = before.to_vec();
            let from = Converged {
                values: &values_before,
                displacement: &before,
            };
            let displacement = self.solve_continued(from, &values, start.as_deref())?;
            if t < 1.0 {
                self.continuation_states += 1;
                self.solved.push((point, displacement.clone()));
                history.push(t, displacement);
            } else {
                reached = displacement;
            }
            values_before = values;
        }
        Ok(reached)
    }

    /// One solve at `x` (input units) continuing from the converged state `from`.
    fn solve_continued(
        &mut self,
        from: Converged,
        x: &[f64],
        start: Option<&[[f64; 3]]>,
    ) -> Result<Vec<[f64; 3]>> {
        let names: Vec<String> = self.inputs.iter().map(|i| i.name.clone()).collect();
        let state = self
            .case
            .solve_continued(&names, from, x, start, &self.options)
            .map_err(|e| Error::Invalid(format!("full solve at {}: {e}", self.describe(x))))?;
        Ok(state.solution.displacement)
    }

    /// Inputs scaled to [0, 1] back in their units.
    fn in_input_units(&self, unit: &[f64]) -> Vec<f64> {
        unit.iter()
            .zip(&self.inputs)
            .map(|(u, s)| s.min + u * (s.max - s.min))
            .collect()
    }

    /// One solve at `x` (input units) from `start` (node displacements, mm).
    fn solve_at(&mut self, x: &[f64], start: Option<&[[f64; 3]]>) -> Result<Vec<[f64; 3]>> {
        for (input, &value) in self.inputs.iter().zip(x) {
            self.case.scenario.set(&input.name, value)?;
        }
        let state = self
            .case
            .solve(&self.options, start)
            .map_err(|e| Error::Invalid(format!("full solve at {}: {e}", self.describe(x))))?;
        Ok(state.solution.displacement)
    }

    /// A model-frame vector in patient RAS.
    fn ras(&self, v: [f64; 3]) -> [f64; 3] {
        to_ras(&self.to_ras, v)
    }

    /// The skin nodes' vectors of a per-node field, in RAS (x y z per skin vertex).
    fn skin_values(&self, field: &[[f64; 3]]) -> Vec<f64> {
        skin_values(&self.skin_nodes, &self.to_ras, field)
    }

    /// `thread1.force = 5 N, ...` for messages.
    pub fn describe(&self, x: &[f64]) -> String {
        self.inputs
            .iter()
            .zip(x)
            .map(|(i, v)| format!("{} = {v} {}", i.name, i.unit))
            .collect::<Vec<_>>()
            .join(", ")
    }

    fn to_unit(&self, x: &[f64]) -> Result<Vec<f64>> {
        if x.len() != self.inputs.len() {
            return Err(Error::Invalid(format!(
                "{} input values for {} inputs",
                x.len(),
                self.inputs.len()
            )));
        }
        Ok(x.iter()
            .zip(&self.inputs)
            .map(|(v, s)| (v - s.min) / (s.max - s.min))
            .collect())
    }

    fn nearest(&self, unit: &[f64]) -> Option<usize> {
        let distance = |p: &[f64]| -> f64 {
            p.iter()
                .zip(unit)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
        };
        (0..self.solved.len())
            .min_by(|&a, &b| distance(&self.solved[a].0).total_cmp(&distance(&self.solved[b].0)))
    }
}

fn to_ras(axes: &[(usize, f64); 3], v: [f64; 3]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for (k, &(axis, sign)) in axes.iter().enumerate() {
        out[axis] = sign * v[k];
    }
    out
}

fn skin_values(nodes: &[u32], axes: &[(usize, f64); 3], field: &[[f64; 3]]) -> Vec<f64> {
    nodes
        .iter()
        .flat_map(|&n| to_ras(axes, field[n as usize]))
        .collect()
}

impl SweepSource for ScenarioSnapshots {
    /// One `Case::sweep` (parabolic predictor) over `values`; each state is kept for the
    /// derivatives and as a start for later solves.
    fn sweep(
        &mut self,
        values: &[f64],
        on_state: &mut dyn FnMut(usize, Vec<f64>) -> Result<()>,
    ) -> Result<()> {
        let [input] = self.inputs.as_slice() else {
            return Err(Error::Invalid(format!(
                "a sweep trains one input, the training has {}",
                self.inputs.len()
            )));
        };
        let (name, low, span) = (input.name.clone(), input.min, input.max - input.min);
        let ScenarioSnapshots {
            case,
            options,
            skin_nodes,
            to_ras,
            solved,
            solve_seconds,
            ..
        } = self;
        let mut clock = Instant::now();
        case.sweep(&name, values, options, |i, value, state| {
            solve_seconds.push(clock.elapsed().as_secs_f64());
            let u = &state.solution.displacement;
            solved.push((vec![(value - low) / span], u.clone()));
            on_state(i, skin_values(skin_nodes, to_ras, u))?;
            clock = Instant::now();
            Ok(())
        })
        .map_err(|e| Error::Invalid(format!("sweep of {name} over {values:?}: {e}")))
    }

    /// The load sensitivity at the held state `value` (solved again, from the nearest held
    /// state, when this run has not solved it).
    fn slope(&mut self, value: f64) -> Result<Vec<f64>> {
        let unit = self.to_unit(&[value])?;
        let held = self
            .solved
            .iter()
            .position(|(p, _)| p[0].to_bits() == unit[0].to_bits());
        let index = match held {
            Some(i) => i,
            None => {
                self.solve(&[value])?;
                self.solved.len() - 1
            }
        };
        let name = self.inputs[0].name.clone();
        self.case.scenario.set(&name, value)?;
        let state = &self.solved[index].1;
        let derivative = self
            .case
            .force_sensitivity(&name, state, &self.options)
            .map_err(|e| Error::Invalid(format!("derivative at {name} = {value}: {e}")))?;
        self.slope_seconds.push(derivative.seconds);
        if derivative.indefinite {
            self.indefinite_slopes.push(value);
        }
        Ok(self.skin_values(&derivative.displacement))
    }
}

/// The unit shown for a dotted scenario name: N for a thread force, 1 for an activation or an
/// amplitude, mm/s² for gravity.
pub fn default_unit(name: &str) -> &'static str {
    if name.ends_with(".force") {
        "N"
    } else if name.starts_with("gravity.g") {
        "mm/s^2"
    } else {
        "1"
    }
}

/// The inputs declared in the scenario's `rom` block (unit from the name when absent); the
/// default of each is the scenario's own value, clamped into the range.
pub fn scenario_inputs(scenario: &Scenario) -> Result<Vec<InputSpec>> {
    let Some(rom) = &scenario.rom else {
        return Ok(Vec::new());
    };
    rom.inputs
        .iter()
        .map(|i| {
            input_spec(
                scenario,
                &i.name,
                i.unit.as_deref().unwrap_or(default_unit(&i.name)),
                i.min,
                i.max,
            )
        })
        .collect()
}

/// One input over `min..max`; its default is the scenario's value, clamped into the range.
pub fn input_spec(
    scenario: &Scenario,
    name: &str,
    unit: &str,
    min: f64,
    max: f64,
) -> Result<InputSpec> {
    let value = scenario.get(name)?;
    Ok(InputSpec {
        name: name.into(),
        unit: unit.into(),
        min,
        max,
        default: value.clamp(min.min(max), max.max(min)),
    })
}

/// Provenance of a ROM trained over `case`: the model file and its size in nodes, the scenario.
pub fn provenance(case: &Case, scenario_label: &str) -> Provenance {
    Provenance {
        model: model_label(case),
        scenario: scenario_label.into(),
        tool_version: env!("CARGO_PKG_VERSION").into(),
        created_utc: super::train::now_utc(),
        patient: None,
    }
}

fn model_label(case: &Case) -> String {
    let model: &FaceModel = &case.model;
    format!(
        "{} ({} nodes, {} elements)",
        case.model_path.file_name().map_or_else(
            || case.model_path.display().to_string(),
            |n| n.to_string_lossy().into_owned()
        ),
        model.mesh.node_count(),
        model.mesh.elements.len()
    )
}

/// For each model axis, the patient-RAS axis it points along and the sign, read from the frame's
/// words; `None` unless the three axes are named and distinct.
fn ras_axes(frame: &ModelFrame) -> Option<[(usize, f64); 3]> {
    let axes = [&frame.x, &frame.y, &frame.z].map(|d| ras_axis(d));
    let [a, b, c] = axes;
    let [a, b, c] = [a?, b?, c?];
    (a.0 != b.0 && b.0 != c.0 && a.0 != c.0).then_some([a, b, c])
}

fn ras_axis(description: &str) -> Option<(usize, f64)> {
    let d = description.to_lowercase();
    let has = |w: &str| d.contains(w);
    if has("left") {
        Some((0, -1.0))
    } else if has("right") {
        Some((0, 1.0))
    } else if has("anterior") || has("out of the face") {
        Some((1, 1.0))
    } else if has("posterior") {
        Some((1, -1.0))
    } else if has("superior") || has("up") {
        Some((2, 1.0))
    } else if has("inferior") || has("down") {
        Some((2, -1.0))
    } else {
        None
    }
}

#[cfg(test)]
mod frame_tests {
    use super::*;

    #[test]
    fn the_generic_model_frame_maps_to_ras_as_a_rotation() {
        let frame = ModelFrame {
            units: "mm".into(),
            x: "toward the subject's left".into(),
            y: "up (superior)".into(),
            z: "out of the face (anterior)".into(),
            origin: String::new(),
        };
        let axes = ras_axes(&frame).expect("named axes");
        assert_eq!(axes, [(0, -1.0), (2, 1.0), (1, 1.0)]);
        // x left -> -R, y up -> S, z out -> A: determinant +1 (no mirror image).
        let mut m = [[0.0; 3]; 3];
        for (k, &(axis, sign)) in axes.iter().enumerate() {
            m[axis][k] = sign;
        }
        let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        assert_eq!(det, 1.0);
        let unnamed = ModelFrame {
            x: "first".into(),
            ..frame
        };
        assert!(ras_axes(&unnamed).is_none());
    }
}

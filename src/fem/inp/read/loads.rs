//! The boundary, load and step keywords of an `.inp` deck: `*BOUNDARY`, `*CLOAD`, `*DLOAD`,
//! `*EQUATION`, `*STEP` and `*STATIC`.

use std::collections::HashMap;

use super::super::lex::{Block, Field};
use super::Reader;
use crate::fem::problem::{BodyLoad, Boundary, DofTerm, LinearConstraint, NodalForce, Step};
use crate::Result;

impl Reader {
    fn dof(&self, block: &Block, field: &Field) -> Result<u8> {
        match block.integer(field, "a degree of freedom 1, 2 or 3")? {
            d @ 1..=3 => Ok(d as u8 - 1),
            _ => Err(block.field_error(
                field,
                "a degree of freedom 1, 2 or 3 (solids have no rotations or temperature)",
            )),
        }
    }

    pub(super) fn boundary(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["OP"])?;
        for record in &block.records {
            let fields = block.at_least(record, 2, "node or set, first dof[, last dof, value]")?;
            let nodes = self.nodes_of(block, &fields[0])?;
            let (first, last, value) = match fields[1].text.to_uppercase().as_str() {
                "ENCASTRE" | "PINNED" => (0, 2, 0.0),
                "XSYMM" => (0, 0, 0.0),
                "YSYMM" => (1, 1, 0.0),
                "ZSYMM" => (2, 2, 0.0),
                _ => {
                    let first = self.dof(block, &fields[1])?;
                    let last = match fields.get(2) {
                        Some(f) if !f.text.is_empty() => self.dof(block, f)?,
                        _ => first,
                    };
                    if last < first {
                        return Err(block.field_error(&fields[2], "a last dof >= the first dof"));
                    }
                    let value = match fields.get(3) {
                        Some(f) if !f.text.is_empty() => block.float(f, "a displacement (mm)")?,
                        _ => 0.0,
                    };
                    (first, last, value)
                }
            };
            for &node in &nodes {
                for dof in first..=last {
                    let entry = Boundary { node, dof, value };
                    upsert(
                        &mut self.problem.boundaries,
                        &mut self.boundary_slots,
                        (node, dof),
                        entry,
                    );
                }
            }
        }
        Ok(())
    }

    pub(super) fn cload(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["OP", "AMPLITUDE", "TIME DELAY"])?;
        let factor = self.amplitude_factor(block)?;
        for record in &block.records {
            let fields = block.at_least(record, 3, "node or set, dof, force (N)")?;
            let nodes = self.nodes_of(block, &fields[0])?;
            let dof = self.dof(block, &fields[1])?;
            let value = factor * block.float(&fields[2], "a force (N)")?;
            for &node in &nodes {
                let entry = NodalForce { node, dof, value };
                upsert(
                    &mut self.problem.forces,
                    &mut self.force_slots,
                    (node, dof),
                    entry,
                );
            }
        }
        Ok(())
    }

    pub(super) fn dload(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["OP"])?;
        for record in &block.records {
            if let Some(face) = record.fields.get(1).and_then(|f| pressure_face(&f.text)) {
                let fields = block.at_least(record, 3, "element or set, Pn, pressure (MPa)")?;
                self.pressure(block, fields, face)?;
                continue;
            }
            if let Some(kind) = record
                .fields
                .get(1)
                .filter(|f| !f.text.eq_ignore_ascii_case("GRAV"))
            {
                return Err(block.field_error(
                    kind,
                    "the load type GRAV or a face pressure P1 to P6 (other distributed loads are \
                     not supported)",
                ));
            }
            let fields = block.at_least(
                record,
                6,
                "element set, GRAV, magnitude (mm/s^2), direction x, y, z; or element or set, \
                 P1 to P6, pressure (MPa)",
            )?;
            let set = fields[0].text.to_uppercase();
            if !self.problem.mesh.element_sets.contains_key(&set) {
                return Err(block.field_error(&fields[0], "the name of an element set of solids"));
            }
            if !fields[1].text.eq_ignore_ascii_case("GRAV") {
                return Err(block.field_error(
                    &fields[1],
                    "the load type GRAV or a face pressure P1 to P6 (other distributed loads are \
                     not supported)",
                ));
            }
            let magnitude = block.float(&fields[2], "a magnitude (mm/s^2)")?;
            let mut direction = [0.0; 3];
            for (d, field) in direction.iter_mut().zip(&fields[3..6]) {
                *d = block.float(field, "a direction component")?;
            }
            let norm = direction.iter().map(|d| d * d).sum::<f64>().sqrt();
            if norm == 0.0 {
                return Err(block.error(record.line, "*DLOAD: the GRAV direction is zero"));
            }
            self.problem.body_loads.push(BodyLoad {
                element_set: set,
                acceleration: direction.map(|d| magnitude * d / norm),
            });
        }
        Ok(())
    }

    pub(super) fn equation(&mut self, block: &Block) -> Result<()> {
        block.check_params(&[])?;
        // One stream of fields: a trailing comma after the last term of an equation does not
        // carry the next equation's count into it (as in CalculiX).
        let stream: Vec<&Field> = block
            .records
            .iter()
            .flat_map(|r| r.fields.iter())
            .filter(|f| !f.text.is_empty())
            .collect();
        let mut at = 0;
        while at < stream.len() {
            let count_field = stream[at];
            let count = block.integer(count_field, "the number of terms")? as usize;
            if count == 0 {
                return Err(block.field_error(count_field, "a number of terms >= 1"));
            }
            if at + 1 + 3 * count > stream.len() {
                return Err(block.error(
                    count_field.line,
                    format!(
                        "*EQUATION: expected {count} terms (node, dof, coefficient), the \
                         block ends after {}",
                        (stream.len() - at - 1) / 3
                    ),
                ));
            }
            let fields: Vec<Field> = stream[at + 1..at + 1 + 3 * count]
                .iter()
                .map(|f| (*f).clone())
                .collect();
            at += 1 + 3 * count;
            let mut terms = Vec::with_capacity(count);
            for term in fields.chunks(3) {
                terms.push(DofTerm {
                    node: self.node_ref(block, &term[0])?,
                    dof: self.dof(block, &term[1])?,
                    coefficient: block.float(&term[2], "a coefficient")?,
                });
            }
            if terms[0].coefficient == 0.0 {
                return Err(block.field_error(
                    &fields[2],
                    "a nonzero first coefficient (its dof is the one eliminated)",
                ));
            }
            self.problem
                .constraints
                .push(LinearConstraint { terms, rhs: 0.0 });
        }
        Ok(())
    }

    pub(super) fn step(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["NLGEOM", "INC", "AMPLITUDE", "PERTURBATION", "NAME"])?;
        if self.in_step {
            return Err(block.keyword_error("the previous *STEP has no *END STEP"));
        }
        if self.steps > 0 {
            return Err(block.keyword_error(
                "a second step: facetwin solves one static step; merge the steps into one",
            ));
        }
        if block.has_flag("PERTURBATION") {
            return Err(block.keyword_error("PERTURBATION steps are not supported"));
        }
        let nlgeom = match block.param("NLGEOM") {
            None => false,
            Some(v) if v.is_empty() || v.eq_ignore_ascii_case("YES") => true,
            Some(v) if v.eq_ignore_ascii_case("NO") => false,
            Some(v) => return Err(block.keyword_error(format!("NLGEOM={v}: expected YES or NO"))),
        };
        self.in_step = true;
        self.steps += 1;
        self.problem.step = Step {
            nlgeom,
            ..Step::default()
        };
        Ok(())
    }

    pub(super) fn static_step(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["SOLVER", "DIRECT", "TIME RESET", "TOTAL TIME"])?;
        if !self.in_step {
            return Err(block.keyword_error("must be inside a *STEP"));
        }
        let Some(record) = block.records.first() else {
            return Ok(());
        };
        if block.records.len() > 1 {
            return Err(block.error(block.records[1].line, "*STATIC: expected one data line"));
        }
        let value = |i: usize, what: &str| -> Result<Option<f64>> {
            match record.fields.get(i) {
                Some(f) if !f.text.is_empty() => {
                    let v = block.float(f, what)?;
                    if v <= 0.0 {
                        return Err(block.field_error(f, &format!("{what} > 0")));
                    }
                    Ok(Some(v))
                }
                _ => Ok(None),
            }
        };
        let total = value(1, "the step time")?.unwrap_or(1.0);
        self.step_time = Some(total);
        let defaults = Step::default();
        let fraction = |v: Option<f64>, default: f64| v.map_or(default, |v| (v / total).min(1.0));
        let step = &mut self.problem.step;
        step.initial_increment = fraction(value(0, "the initial increment")?, 1.0);
        step.min_increment = fraction(value(2, "the minimum increment")?, defaults.min_increment);
        step.max_increment = fraction(value(3, "the maximum increment")?, 1.0);
        if block.has_flag("DIRECT") {
            step.min_increment = step.initial_increment;
            step.max_increment = step.initial_increment;
        }
        if step.min_increment > step.initial_increment {
            step.min_increment = step.initial_increment;
        }
        Ok(())
    }
}

/// A later value for the same node and dof replaces the earlier one (CalculiX's OP=MOD).
fn upsert<T>(list: &mut Vec<T>, slots: &mut HashMap<(u32, u8), usize>, key: (u32, u8), entry: T) {
    match slots.get(&key) {
        Some(&slot) => list[slot] = entry,
        None => {
            slots.insert(key, list.len());
            list.push(entry);
        }
    }
}

/// The face number of a pressure load type `P1` to `P6`.
fn pressure_face(text: &str) -> Option<usize> {
    let digits = text.strip_prefix('P').or_else(|| text.strip_prefix('p'))?;
    digits.parse::<usize>().ok().filter(|f| (1..=6).contains(f))
}

//! The material and section keywords of an `.inp` deck: `*MATERIAL` and its `*ELASTIC`,
//! `*HYPERELASTIC` and `*DENSITY`, and `*SOLID SECTION`.

use super::super::lex::Block;
use super::Reader;
use crate::fem::material::MaterialModel;
use crate::fem::problem::{NamedMaterial, Section};
use crate::Result;

impl Reader {
    pub(super) fn material(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["NAME"])?;
        let name = block.required_param("NAME")?.to_uppercase();
        if self.material_lines.contains_key(&name) {
            return Err(block.keyword_error(format!("material {name} is defined twice")));
        }
        self.material_lines
            .insert(name.clone(), (block.file.clone(), block.line));
        self.problem.materials.push(NamedMaterial {
            name,
            // Replaced by the *ELASTIC or *HYPERELASTIC that follows; checked in `finish`.
            model: MaterialModel::LinearElastic {
                youngs_modulus: f64::NAN,
                poisson_ratio: f64::NAN,
            },
            density: 0.0,
        });
        self.current_material = Some(self.problem.materials.len() - 1);
        Ok(())
    }

    /// The numbers of a material property: exactly one data line (no temperature tables).
    fn property_values(&self, block: &Block, count: usize, what: &str) -> Result<Vec<f64>> {
        let [record] = block.records.as_slice() else {
            let line = block.records.get(1).map_or(block.line, |r| r.line);
            return Err(block.error(
                line,
                format!(
                    "*{}: expected one data line with {what} (temperature-dependent tables are \
                     not supported)",
                    block.name
                ),
            ));
        };
        if record.fields.len() > count + 1 {
            return Err(block.field_error(&record.fields[count + 1], &format!("{what}, no more")));
        }
        let mut values = vec![0.0; count];
        for (value, field) in values.iter_mut().zip(&record.fields) {
            if !field.text.is_empty() {
                *value = block.float(field, what)?;
            }
        }
        if let Some(temperature) = record.fields.get(count) {
            if !temperature.text.is_empty() {
                block.float(temperature, "a temperature")?;
            }
        }
        Ok(values)
    }

    pub(super) fn material_property(&mut self, block: &Block) -> Result<()> {
        let Some(index) = self.current_material else {
            return Err(block.keyword_error("must follow a *MATERIAL, NAME=..."));
        };
        let first_line = block.records.first().map_or(block.line, |r| r.line);
        let positive = |value: f64, what: &str| -> Result<()> {
            if value > 0.0 {
                Ok(())
            } else {
                Err(block.error(
                    first_line,
                    format!("*{}: {what} must be > 0, found {value}", block.name),
                ))
            }
        };
        match block.name.as_str() {
            "DENSITY" => {
                block.check_params(&[])?;
                let v = self.property_values(block, 1, "density (t/mm^3)")?;
                self.problem.materials[index].density = v[0];
            }
            "ELASTIC" => {
                block.check_params(&["TYPE"])?;
                if block
                    .param("TYPE")
                    .is_some_and(|t| !t.eq_ignore_ascii_case("ISO"))
                {
                    return Err(block.keyword_error("only TYPE=ISO (isotropic) is supported"));
                }
                let v = self.property_values(block, 2, "Young's modulus (MPa), Poisson's ratio")?;
                positive(v[0], "Young's modulus")?;
                if !(-1.0..0.5).contains(&v[1]) {
                    return Err(block.error(
                        first_line,
                        format!(
                            "*ELASTIC: Poisson's ratio must be in (-1, 0.5), found {}",
                            v[1]
                        ),
                    ));
                }
                self.problem.materials[index].model = MaterialModel::LinearElastic {
                    youngs_modulus: v[0],
                    poisson_ratio: v[1],
                };
            }
            _ => {
                let model = self.hyperelastic(block, &positive)?;
                self.problem.materials[index].model = model;
            }
        }
        Ok(())
    }

    fn hyperelastic(
        &self,
        block: &Block,
        positive: &dyn Fn(f64, &str) -> Result<()>,
    ) -> Result<MaterialModel> {
        let options: Vec<&str> = block.params.iter().map(|(k, _)| k.as_str()).collect();
        let model = match options.as_slice() {
            ["NEO HOOKE"] => {
                let v = self.property_values(block, 2, "C10 (MPa), D1 (1/MPa)")?;
                positive(v[1], "D1 (CalculiX has no incompressible solids; give D1)")?;
                MaterialModel::NeoHookean {
                    c10: v[0],
                    d1: v[1],
                }
            }
            ["MOONEY-RIVLIN"] => {
                let v = self.property_values(block, 3, "C10, C01 (MPa), D1 (1/MPa)")?;
                positive(v[2], "D1 (CalculiX has no incompressible solids; give D1)")?;
                MaterialModel::MooneyRivlin {
                    c10: v[0],
                    c01: v[1],
                    d1: v[2],
                }
            }
            ["YEOH"] => {
                let v =
                    self.property_values(block, 6, "C10, C20, C30 (MPa), D1, D2, D3 (1/MPa)")?;
                positive(v[3], "D1 (CalculiX has no incompressible solids; give D1)")?;
                // D2, D3 >= 1e30 is the writer's spelling of "no term" (see `NO_TERM_D`).
                let term = |d: f64| {
                    if d >= super::super::write::NO_TERM_D {
                        0.0
                    } else {
                        d
                    }
                };
                MaterialModel::Yeoh {
                    c10: v[0],
                    c20: v[1],
                    c30: v[2],
                    d1: v[3],
                    d2: term(v[4]),
                    d3: term(v[5]),
                }
            }
            _ => {
                return Err(block.keyword_error(
                    "supported models: NEO HOOKE, MOONEY-RIVLIN, YEOH (one of them, given \
                     explicitly)",
                ))
            }
        };
        Ok(model)
    }

    pub(super) fn solid_section(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["ELSET", "MATERIAL"])?;
        let set = block.required_param("ELSET")?.to_uppercase();
        let material = block.required_param("MATERIAL")?.to_uppercase();
        let solids = self.problem.mesh.element_sets.contains_key(&set);
        let trusses = self.truss_sets.get(&set).cloned();
        if !solids && trusses.is_none() {
            return Err(block.keyword_error(format!(
                "element set {set} is not defined (by *ELSET or *ELEMENT, ELSET= above)"
            )));
        }
        if solids {
            self.problem.sections.push(Section {
                element_set: set.clone(),
                material: material.clone(),
            });
            self.section_lines.push((block.file.clone(), block.line));
        }
        if let Some(trusses) = trusses {
            let area = match block.records.first() {
                Some(record) if !record.fields.is_empty() => {
                    block.float(&record.fields[0], "the truss cross-section area (mm^2)")?
                }
                _ => {
                    return Err(block.keyword_error(format!(
                        "set {set} holds T3D2 trusses: give the cross-section area (mm^2) on \
                         the data line"
                    )))
                }
            };
            if area <= 0.0 {
                return Err(block.keyword_error(format!("truss area must be > 0, found {area}")));
            }
            for index in trusses {
                self.trusses[index as usize].section = Some((area, material.clone()));
            }
        }
        Ok(())
    }
}

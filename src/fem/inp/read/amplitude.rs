//! `*AMPLITUDE, NAME=` tables (`time, value` pairs, step time) and the `AMPLITUDE=` (with
//! `TIME DELAY=`) of `*CLOAD`. facetwin's static step scales every load in proportion to the
//! load fraction, so a load with an amplitude is applied as its value at the end of the step,
//! `A(step time - delay)` (linear between the table's points, its end values beyond them): the
//! same final state for elastic and hyperelastic materials, whose static answer does not depend
//! on the load path. The deck's warnings say so.

use super::super::lex::Block;
use super::Reader;
use crate::Result;

impl Reader {
    pub(super) fn amplitude(&mut self, block: &Block) -> Result<()> {
        block.check_params(&["NAME", "TIME", "USER"])?;
        if block.has_flag("USER") {
            return Err(block.keyword_error(
                "USER amplitudes (a Fortran subroutine of CalculiX) are not supported: give the \
                 amplitude as a table of time, value pairs",
            ));
        }
        if block
            .param("TIME")
            .is_some_and(|t| !t.eq_ignore_ascii_case("STEP TIME"))
        {
            return Err(block.keyword_error("only TIME=STEP TIME (the default) is supported"));
        }
        let name = block.required_param("NAME")?.to_uppercase();
        let values: Vec<f64> = block
            .records
            .iter()
            .flat_map(|r| r.fields.iter())
            .filter(|f| !f.text.is_empty())
            .map(|f| block.float(f, "a time or an amplitude value"))
            .collect::<Result<_>>()?;
        if values.is_empty() || values.len() % 2 != 0 {
            return Err(block.keyword_error("expected time, value pairs"));
        }
        let points: Vec<(f64, f64)> = values.chunks(2).map(|p| (p[0], p[1])).collect();
        if points.windows(2).any(|w| w[1].0 < w[0].0) {
            return Err(block.keyword_error("the times must not decrease"));
        }
        self.amplitudes.insert(name, points);
        Ok(())
    }

    /// The factor a load block's `AMPLITUDE=` gives its values at the end of the step (1
    /// without one).
    pub(super) fn amplitude_factor(&mut self, block: &Block) -> Result<f64> {
        let Some(name) = block.param("AMPLITUDE") else {
            return Ok(1.0);
        };
        let points = self.amplitudes.get(&name.to_uppercase()).ok_or_else(|| {
            block.keyword_error(format!(
                "AMPLITUDE={name} is not defined by an *AMPLITUDE above"
            ))
        })?;
        let delay = match block.param("TIME DELAY") {
            Some(text) => text.trim().parse::<f64>().map_err(|_| {
                block.keyword_error(format!("TIME DELAY={text}: expected a time (s)"))
            })?,
            None => 0.0,
        };
        let time = self.step_time.unwrap_or(1.0) - delay;
        let factor = interpolate(points, time);
        self.problem.warnings.push(format!(
            "{}:{}: *{}, AMPLITUDE={name}: applied as its value at the end of the step, \
             A({time}) = {factor} (the static answer of an elastic material does not depend on \
             the load path)",
            block.file, block.line, block.name
        ));
        Ok(factor)
    }
}

/// The piecewise linear amplitude at `t`, its end values beyond the table.
fn interpolate(points: &[(f64, f64)], t: f64) -> f64 {
    let (first, last) = (points[0], points[points.len() - 1]);
    if t <= first.0 {
        return first.1;
    }
    if t >= last.0 {
        return last.1;
    }
    let k = points.windows(2).position(|w| t <= w[1].0).unwrap_or(0);
    let ((t0, v0), (t1, v1)) = (points[k], points[k + 1]);
    if t1 == t0 {
        v1
    } else {
        v0 + (v1 - v0) * (t - t0) / (t1 - t0)
    }
}

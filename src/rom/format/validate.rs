//! The checks of a decoded (or about to be encoded) ROM: every count, index and value the
//! evaluator and the page rely on, each failure a [`RomError::Inconsistent`] naming the field.

use super::{CornerUvs, InterpolationKind, ModeData, RomError, RomFile, RomHeader, Skin};

pub(super) fn inconsistent(message: impl Into<String>) -> RomError {
    RomError::Inconsistent(message.into())
}

pub(super) fn validate_header(header: &RomHeader) -> Result<(), RomError> {
    if header.inputs.is_empty() {
        return Err(inconsistent("the header lists no inputs"));
    }
    for (i, input) in header.inputs.iter().enumerate() {
        let ordered = input.min.is_finite() && input.max.is_finite() && input.min < input.max;
        if !ordered {
            return Err(inconsistent(format!(
                "input {i} ({}) has range [{}, {}]: min must be finite and below max",
                input.name, input.min, input.max
            )));
        }
        if !(input.min <= input.default && input.default <= input.max) {
            return Err(inconsistent(format!(
                "input {i} ({}) has default {} outside its range [{}, {}]",
                input.name, input.default, input.min, input.max
            )));
        }
        if header.inputs[..i].iter().any(|o| o.name == input.name) {
            return Err(inconsistent(format!(
                "input name {} appears twice",
                input.name
            )));
        }
    }
    let one_input = !header.interpolation.is_rbf();
    if header.inputs.len() > 1 && one_input {
        return Err(inconsistent(format!(
            "the cubic spline interpolates one input, the header lists {}",
            header.inputs.len()
        )));
    }
    if let InterpolationKind::CubicSplineLogWarped { scale }
    | InterpolationKind::CubicHermiteLogWarped { scale }
    | InterpolationKind::RbfCubicLinearLogWarped { scale }
    | InterpolationKind::RbfCubicHermiteLogWarped { scale } = header.interpolation
    {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(inconsistent(format!(
                "the log warp's scale is {scale}: it must be positive"
            )));
        }
    }
    let tolerance = header.tolerance_mm;
    if !(tolerance.is_finite() && tolerance > 0.0) {
        return Err(inconsistent(format!(
            "tolerance_mm is {tolerance}: it must be positive"
        )));
    }
    Ok(())
}

pub(super) fn validate_skin(header: &RomHeader, skin: &Skin) -> Result<(), RomError> {
    let n = skin.positions.len();
    if n == 0 {
        return Err(inconsistent("the skin has no vertices"));
    }
    if u32::try_from(n).is_err() {
        return Err(inconsistent(format!(
            "the skin has {n} vertices, more than u32 indices allow"
        )));
    }
    check_len("node numbers (NODE)", skin.node_ids.len(), n)?;
    check_len("region labels (REGN)", skin.region_labels.len(), n)?;
    if let Some(uvs) = &skin.uvs {
        check_len("texture coordinates (UVS0)", uvs.len(), n)?;
        check_finite("texture coordinates (UVS0)", uvs.as_flattened())?;
    }
    if let Some(corners) = &skin.corner_uvs {
        validate_corner_uvs(skin, corners)?;
    }
    check_finite("vertex positions (VPOS)", skin.positions.as_flattened())?;
    if let Some(t) = skin
        .triangles
        .iter()
        .position(|t| t.iter().any(|&v| v as usize >= n))
    {
        return Err(inconsistent(format!(
            "triangle {t} refers to vertex {:?}, the skin has {n} vertices",
            skin.triangles[t]
        )));
    }
    let regions = header.regions.len();
    if let Some(v) = skin
        .region_labels
        .iter()
        .position(|&r| r as usize >= regions)
    {
        return Err(inconsistent(format!(
            "vertex {v} has region label {}, the header names {regions} regions",
            skin.region_labels[v]
        )));
    }
    check_len(
        "landmark vertices (LMRK)",
        skin.landmark_vertices.len(),
        header.landmarks.len(),
    )?;
    if let Some(l) = skin.landmark_vertices.iter().position(|&v| v as usize >= n) {
        return Err(inconsistent(format!(
            "landmark {} is at vertex {}, the skin has {n} vertices",
            header.landmarks[l], skin.landmark_vertices[l]
        )));
    }
    check_len(
        "thread paths (THRO)",
        skin.thread_paths.len(),
        header.threads.len(),
    )?;
    for (path, name) in skin.thread_paths.iter().zip(&header.threads) {
        check_finite(&format!("thread path {name} (THRP)"), path.as_flattened())?;
    }
    Ok(())
}

pub(super) fn validate_corner_uvs(skin: &Skin, corners: &CornerUvs) -> Result<(), RomError> {
    // The per-vertex UVs are what older readers (and the glTF export) use: keep them required.
    if skin.uvs.is_none() {
        return Err(inconsistent(
            "corner texture coordinates (UVCI, UVCT) without per-vertex ones (UVS0)",
        ));
    }
    check_len(
        "corner texture coordinate indices (UVCI), triangles",
        corners.indices.len(),
        skin.triangles.len(),
    )?;
    check_finite(
        "corner texture coordinates (UVCT)",
        corners.table.as_flattened(),
    )?;
    let u = corners.table.len();
    if let Some(t) = corners
        .indices
        .iter()
        .position(|c| c.iter().any(|&i| i as usize >= u))
    {
        return Err(inconsistent(format!(
            "corner texture coordinate indices (UVCI) of triangle {t} are {:?}, the table (UVCT) has {u} coordinates",
            corners.indices[t]
        )));
    }
    Ok(())
}

pub(super) fn validate_reduced(rom: &RomFile) -> Result<(), RomError> {
    let header = &rom.header;
    let n3 = 3 * rom.skin.positions.len();
    let k = rom.modes.scales.len();
    let d = header.inputs.len();
    check_len("mean displacement (MEAN)", rom.mean.len(), n3)?;
    check_finite("mean displacement (MEAN)", &rom.mean)?;
    check_len("header modes.count", header.modes.count as usize, k)?;
    if header.modes.encoding != rom.modes.data.encoding() {
        return Err(inconsistent(format!(
            "the header says the modes are {:?}, the data are {:?}",
            header.modes.encoding,
            rom.modes.data.encoding()
        )));
    }
    check_finite("mode scales (MSCL)", &rom.modes.scales)?;
    let expected = k
        .checked_mul(n3)
        .ok_or_else(|| inconsistent("mode count overflows"))?;
    check_len("modes (MODE)", rom.modes.data.len(), expected)?;
    if let ModeData::F32(values) = &rom.modes.data {
        check_finite("modes (MODE)", values)?;
    }
    let samples = &rom.interpolation.samples;
    if samples.is_empty() || samples.len() % d != 0 {
        return Err(inconsistent(format!(
            "{} interpolation sample values (IKNT) is not a positive multiple of {d} inputs",
            samples.len()
        )));
    }
    check_finite("interpolation samples (IKNT)", samples)?;
    let s = samples.len() / d;
    let coefficients = s
        .checked_mul(k)
        .ok_or_else(|| inconsistent("sample count overflows"))?;
    check_len(
        "reduced coordinates (ICOF)",
        rom.interpolation.coordinates.len(),
        coefficients,
    )?;
    check_finite("reduced coordinates (ICOF)", &rom.interpolation.coordinates)?;
    let slopes = &rom.interpolation.slopes;
    if header.interpolation.has_slopes() {
        // One derivative per input at every sample.
        let derivatives = coefficients
            .checked_mul(d)
            .ok_or_else(|| inconsistent("slope count overflows"))?;
        check_len(
            "slopes of the reduced coordinates (ISLP)",
            slopes.len(),
            derivatives,
        )?;
        check_finite("slopes of the reduced coordinates (ISLP)", slopes)?;
    } else if !slopes.is_empty() {
        return Err(inconsistent(format!(
            "slopes (ISLP) given for the {:?} interpolation, which uses none",
            header.interpolation
        )));
    }
    let bound = header.modes.quantization_bound_mm;
    if !(bound.is_finite() && bound >= 0.0) {
        return Err(inconsistent(format!("quantization_bound_mm is {bound}")));
    }
    Ok(())
}

pub(super) fn check_len(what: &str, found: usize, expected: usize) -> Result<(), RomError> {
    if found == expected {
        Ok(())
    } else {
        Err(inconsistent(format!(
            "{what}: {found} values where {expected} are expected"
        )))
    }
}

pub(super) fn check_finite<T: Into<f64> + Copy>(what: &str, values: &[T]) -> Result<(), RomError> {
    match values.iter().position(|v| !(*v).into().is_finite()) {
        None => Ok(()),
        Some(i) => Err(inconsistent(format!("{what}: value {i} is not finite"))),
    }
}

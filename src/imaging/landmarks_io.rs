//! Landmarks: 3D Slicer markups (`.mrk.json`, read and write) and menpo `.ljson` (read).
//!
//! Slicer files store control points in LPS (the default since Slicer 4.11) or RAS; facetwin
//! works in RAS, so LPS points have x and y negated on read, and files are written in LPS with
//! `coordinateSystem` said explicitly, as Slicer writes them.
//!
//! menpo `.ljson` points carry no names, only an order. For the 68-point iBUG (Multi-PIE) markup
//! they are named `ibug_01` .. `ibug_68`, 1-based as in the iBUG figure (`ibug_31` is the nose
//! tip, `ibug_37` the outer corner of the subject's right eye, `ibug_49` the right mouth corner);
//! other point counts are named `<group>_<n>`, also 1-based. The file's labelled groups (chin,
//! nose, mouth ...) are kept as index lists in [`LjsonLandmarks::groups`].

use std::path::Path;

use serde_json::{json, Value};

use crate::mesh::Landmarks;
use crate::{Error, Result};

/// Reads a Slicer `.mrk.json` (every markup node's defined control points), in RAS mm.
pub fn read_slicer_markups(path: impl AsRef<Path>) -> Result<Landmarks> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_slicer_markups(&text, &path.display().to_string())
}

pub fn parse_slicer_markups(text: &str, file: &str) -> Result<Landmarks> {
    let root: Value = serde_json::from_str(text)
        .map_err(|e| Error::parse(file, e.line(), format!("not JSON: {e}")))?;
    let markups = root
        .get("markups")
        .and_then(Value::as_array)
        .ok_or_else(|| {
            Error::Invalid(format!(
                "{file}: no 'markups' array: not a Slicer markups file"
            ))
        })?;
    let mut out = Landmarks::default();
    for (m, markup) in markups.iter().enumerate() {
        let system = markup
            .get("coordinateSystem")
            .and_then(Value::as_str)
            .unwrap_or("LPS");
        let flip = match system {
            "LPS" => -1.0,
            "RAS" => 1.0,
            other => {
                return Err(Error::Invalid(format!(
                    "{file}: markup {m}: coordinateSystem '{other}' is neither LPS nor RAS"
                )))
            }
        };
        if let Some(units) = markup.get("coordinateUnits").and_then(Value::as_str) {
            if units != "mm" {
                return Err(Error::Invalid(format!(
                    "{file}: markup {m}: coordinateUnits '{units}'; only mm is supported"
                )));
            }
        }
        let points = markup
            .get("controlPoints")
            .and_then(Value::as_array)
            .map(Vec::as_slice)
            .unwrap_or(&[]);
        for (p, point) in points.iter().enumerate() {
            if point.get("positionStatus").and_then(Value::as_str) == Some("undefined") {
                continue;
            }
            let pos = point
                .get("position")
                .and_then(Value::as_array)
                .filter(|a| a.len() == 3)
                .and_then(|a| Some([a[0].as_f64()?, a[1].as_f64()?, a[2].as_f64()?]))
                .ok_or_else(|| {
                    Error::Invalid(format!(
                        "{file}: markup {m}, control point {p}: 'position' is not three numbers"
                    ))
                })?;
            let label = point
                .get("label")
                .and_then(Value::as_str)
                .map(str::to_owned)
                .unwrap_or_else(|| format!("point_{}", out.names.len() + 1));
            out.names.push(label);
            out.positions.push([flip * pos[0], flip * pos[1], pos[2]]);
        }
    }
    Ok(out)
}

/// Writes RAS landmarks as a Slicer point list (`.mrk.json`, LPS, mm), atomically.
pub fn write_slicer_markups(path: impl AsRef<Path>, landmarks: &Landmarks) -> Result<()> {
    let path = path.as_ref();
    let text = slicer_markups_json(landmarks);
    super::write_atomic(path, text.as_bytes())
}

/// Writes RAS landmarks as a Slicer point list with a description per point (e.g. an automatic
/// landmark's confidence and rule), atomically; see [`write_slicer_markups`].
pub fn write_slicer_markups_described(
    path: impl AsRef<Path>,
    landmarks: &Landmarks,
    descriptions: &[String],
) -> Result<()> {
    let path = path.as_ref();
    let text = slicer_markups_json_described(landmarks, descriptions);
    super::write_atomic(path, text.as_bytes())
}

pub fn slicer_markups_json(landmarks: &Landmarks) -> String {
    slicer_markups_json_described(landmarks, &[])
}

/// The Slicer point list of RAS `landmarks` (written in LPS, `coordinateSystem` stated), point
/// `i` described by `descriptions[i]` (empty where there is none).
pub fn slicer_markups_json_described(landmarks: &Landmarks, descriptions: &[String]) -> String {
    let points: Vec<Value> = landmarks
        .names
        .iter()
        .zip(&landmarks.positions)
        .enumerate()
        .map(|(i, (name, p))| {
            json!({
                "id": (i + 1).to_string(),
                "label": name,
                "description": descriptions.get(i).map_or("", String::as_str),
                "associatedNodeID": "",
                "position": [-p[0], -p[1], p[2]],
                "orientation": [-1.0, -0.0, -0.0, -0.0, -1.0, -0.0, 0.0, 0.0, 1.0],
                "selected": true,
                "locked": false,
                "visibility": true,
                "positionStatus": "defined"
            })
        })
        .collect();
    let root = json!({
        "@schema": "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.3.json#",
        "markups": [{
            "type": "Fiducial",
            "coordinateSystem": "LPS",
            "coordinateUnits": "mm",
            "locked": false,
            "labelFormat": "%N-%d",
            "controlPoints": points,
        }]
    });
    serde_json::to_string_pretty(&root).unwrap_or_default()
}

/// The labelled groups of an ljson group: (label, 0-based point indices below `count`).
fn ljson_groups(group: &Value, count: usize) -> Vec<(String, Vec<usize>)> {
    let mut groups = Vec::new();
    for label in group
        .get("labels")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
    {
        let name = label
            .get("label")
            .and_then(Value::as_str)
            .unwrap_or("")
            .to_owned();
        let mask: Vec<usize> = label
            .get("mask")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
            .filter_map(|v| v.as_u64().map(|x| x as usize))
            .filter(|&i| i < count)
            .collect();
        groups.push((name, mask));
    }
    groups
}

/// The file indices in iBUG-68 order, when the labels say the points are stored by group in
/// another order. menpo's older files (the sample `james.ljson`) store chin, leye, reye,
/// leyebrow, nose, reyebrow, mouth one after the other; iBUG numbers jaw, the image-left (subject's
/// right) brow, the other brow, nose, image-left eye, other eye, mouth. Naming the points by file
/// position would pair eyes with brows and fold the thin-plate spline. `None` when the labels are
/// not the 7 iBUG groups (the file order is then taken as iBUG order).
fn ibug_order(groups: &[(String, Vec<usize>)], count: usize) -> Option<Vec<usize>> {
    if count != 68 {
        return None;
    }
    let canonical = |label: &str| {
        let l = label.to_lowercase().replace(['_', ' '], "");
        let l = l.replace("left", "l").replace("right", "r");
        match l.as_str() {
            "chin" | "jaw" => Some(0),
            "leyebrow" => Some(1),
            "reyebrow" => Some(2),
            "nose" => Some(3),
            "leye" => Some(4),
            "reye" => Some(5),
            "mouth" => Some(6),
            _ => None,
        }
    };
    const SIZES: [usize; 7] = [17, 5, 5, 9, 6, 6, 20];
    let mut by_part: [Option<&Vec<usize>>; 7] = [None; 7];
    for (label, mask) in groups {
        let part = canonical(label)?;
        if mask.len() != SIZES[part] || by_part[part].is_some() {
            return None;
        }
        by_part[part] = Some(mask);
    }
    let order: Vec<usize> = by_part
        .iter()
        .flatten()
        .flat_map(|m| m.iter().copied())
        .collect();
    let mut seen = vec![false; count];
    for &i in &order {
        if std::mem::replace(&mut seen[i], true) {
            return None;
        }
    }
    (order.len() == count).then_some(order)
}

/// menpo landmarks with the file's labelled groups.
#[derive(Clone, Debug, Default)]
pub struct LjsonLandmarks {
    pub landmarks: Landmarks,
    /// (label, 0-based point indices), in file order.
    pub groups: Vec<(String, Vec<usize>)>,
}

/// Reads a menpo `.ljson` (version 1, 2 or 3). With several groups, the one named `LJSON` or the
/// first is taken. Positions as stored (the scan's frame, mm for the sample).
pub fn read_ljson(path: impl AsRef<Path>) -> Result<LjsonLandmarks> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_ljson(&text, &path.display().to_string())
}

pub fn parse_ljson(text: &str, file: &str) -> Result<LjsonLandmarks> {
    let root: Value = serde_json::from_str(text)
        .map_err(|e| Error::parse(file, e.line(), format!("not JSON: {e}")))?;
    let (group_name, group) = match root.get("groups").and_then(Value::as_object) {
        Some(groups) => {
            let (name, g) = groups
                .get_key_value("LJSON")
                .or_else(|| groups.iter().next())
                .ok_or_else(|| Error::Invalid(format!("{file}: 'groups' is empty")))?;
            (name.clone(), g)
        }
        None => ("LJSON".to_string(), &root),
    };
    let points = group
        .get("landmarks")
        .and_then(|l| l.get("points"))
        .and_then(Value::as_array)
        .ok_or_else(|| {
            Error::Invalid(format!(
                "{file}: no landmarks.points array: not a menpo .ljson file"
            ))
        })?;
    let mut positions = Vec::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        let xyz = p
            .as_array()
            .filter(|a| a.len() == 3)
            .and_then(|a| Some([a[0].as_f64()?, a[1].as_f64()?, a[2].as_f64()?]))
            .ok_or_else(|| {
                Error::Invalid(format!(
                    "{file}: point {i} is not three numbers (2D landmarks or a missing point, null, are not supported)"
                ))
            })?;
        positions.push(xyz);
    }
    let mut groups = ljson_groups(group, positions.len());
    if let Some(order) = ibug_order(&groups, positions.len()) {
        positions = order.iter().map(|&i| positions[i]).collect();
        let mut new_index = vec![0; order.len()];
        for (new, &old) in order.iter().enumerate() {
            new_index[old] = new;
        }
        for (_, mask) in &mut groups {
            for i in mask.iter_mut() {
                *i = new_index[*i];
            }
        }
    }
    let prefix = if positions.len() == 68 {
        "ibug".to_string()
    } else {
        group_name.to_lowercase()
    };
    let width = if positions.len() >= 100 { 3 } else { 2 };
    let names = (1..=positions.len())
        .map(|n| format!("{prefix}_{n:0width$}"))
        .collect();
    Ok(LjsonLandmarks {
        landmarks: Landmarks { names, positions },
        groups,
    })
}

/// Reads landmarks by extension: `.mrk.json` / `.json` (Slicer) or `.ljson` (menpo).
pub fn read_landmarks(path: impl AsRef<Path>) -> Result<Landmarks> {
    let path = path.as_ref();
    let name = path.to_string_lossy().to_ascii_lowercase();
    if name.ends_with(".ljson") {
        Ok(read_ljson(path)?.landmarks)
    } else if name.ends_with(".json") {
        read_slicer_markups(path)
    } else {
        Err(Error::Invalid(format!(
            "{}: unknown landmark format (facetwin reads Slicer .mrk.json and menpo .ljson)",
            path.display()
        )))
    }
}

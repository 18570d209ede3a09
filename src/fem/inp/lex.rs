//! The `.inp` lexer: a deck's lines (following `*INCLUDE`) -> keyword blocks of data records,
//! each field with the file and line it came from, for [`super::read`] to interpret.

use std::path::{Path, PathBuf};
use std::rc::Rc;

use crate::{Error, Result};

/// One non-comment line of a deck, with where it came from.
pub(super) struct RawLine {
    pub(super) file: Rc<str>,
    pub(super) number: usize,
    pub(super) text: String,
}

pub(super) fn load_lines(path: &Path, lines: &mut Vec<RawLine>, depth: usize) -> Result<()> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let file: Rc<str> = Rc::from(path.display().to_string());
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    push_text_lines(&text, &file, &dir, lines, depth)
}

pub(super) fn push_text_lines(
    text: &str,
    file: &Rc<str>,
    dir: &Path,
    lines: &mut Vec<RawLine>,
    depth: usize,
) -> Result<()> {
    for (i, line) in text.lines().enumerate() {
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with("**") {
            continue;
        }
        if let Some(include) = include_target(trimmed) {
            let Some(target) = include else {
                return Err(Error::parse(
                    file.to_string(),
                    i + 1,
                    "*INCLUDE needs INPUT=FILE",
                ));
            };
            if depth > 16 {
                return Err(Error::parse(
                    file.to_string(),
                    i + 1,
                    "*INCLUDE nested more than 16 deep (a file including itself?)",
                ));
            }
            let path: PathBuf = dir.join(target);
            load_lines(&path, lines, depth + 1)?;
            continue;
        }
        lines.push(RawLine {
            file: file.clone(),
            number: i + 1,
            text: trimmed.to_string(),
        });
    }
    Ok(())
}

/// `Some(Some(file))` for `*INCLUDE, INPUT=file`, `Some(None)` for an `*INCLUDE` without INPUT.
pub(super) fn include_target(line: &str) -> Option<Option<String>> {
    let mut parts = line.split(',');
    let head = parts.next()?.trim();
    if !head.starts_with('*') || normalize_name(&head[1..]) != "INCLUDE" {
        return None;
    }
    for part in parts {
        if let Some((key, value)) = part.split_once('=') {
            if normalize_name(key) == "INPUT" {
                return Some(Some(value.trim().to_string()));
            }
        }
    }
    Some(None)
}

/// Upper case with runs of blanks collapsed to one space: `*solid  section` -> `SOLID SECTION`.
pub(super) fn normalize_name(text: &str) -> String {
    text.split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .to_uppercase()
}

/// One comma-separated field of a data line and the line it is on.
#[derive(Clone, Debug)]
pub(super) struct Field {
    pub(super) text: String,
    pub(super) line: usize,
}

/// A data record: the fields of one data line and its continuations.
#[derive(Debug)]
pub(super) struct Record {
    pub(super) line: usize,
    pub(super) fields: Vec<Field>,
}

/// A keyword line and the data records under it.
pub(super) struct Block {
    pub(super) file: Rc<str>,
    pub(super) line: usize,
    pub(super) name: String,
    /// Parameter names in upper case; values as written (trimmed).
    pub(super) params: Vec<(String, Option<String>)>,
    pub(super) records: Vec<Record>,
}

impl Block {
    pub(super) fn error(&self, line: usize, message: impl Into<String>) -> Error {
        Error::parse(self.file.to_string(), line, message)
    }

    pub(super) fn keyword_error(&self, message: impl Into<String>) -> Error {
        self.error(self.line, format!("*{}: {}", self.name, message.into()))
    }

    pub(super) fn param(&self, name: &str) -> Option<&str> {
        self.params
            .iter()
            .find(|(key, _)| key == name)
            .map(|(_, value)| value.as_deref().unwrap_or(""))
    }

    pub(super) fn has_flag(&self, name: &str) -> bool {
        self.params.iter().any(|(key, _)| key == name)
    }

    pub(super) fn required_param(&self, name: &str) -> Result<String> {
        match self.param(name) {
            Some(value) if !value.is_empty() => Ok(value.to_string()),
            _ => Err(self.keyword_error(format!("needs the parameter {name}="))),
        }
    }

    pub(super) fn check_params(&self, allowed: &[&str]) -> Result<()> {
        for (key, _) in &self.params {
            if !allowed.contains(&key.as_str()) {
                return Err(self.keyword_error(format!(
                    "unknown parameter {key}; supported: {}",
                    if allowed.is_empty() {
                        "none".to_string()
                    } else {
                        allowed.join(", ")
                    }
                )));
            }
        }
        Ok(())
    }

    pub(super) fn field_error(&self, field: &Field, expected: &str) -> Error {
        self.error(
            field.line,
            format!(
                "*{}: expected {expected}, found '{}'",
                self.name, field.text
            ),
        )
    }

    pub(super) fn float(&self, field: &Field, what: &str) -> Result<f64> {
        parse_float(&field.text)
            .filter(|v| v.is_finite())
            .ok_or_else(|| self.field_error(field, what))
    }

    pub(super) fn integer(&self, field: &Field, what: &str) -> Result<u64> {
        field
            .text
            .parse::<u64>()
            .map_err(|_| self.field_error(field, what))
    }

    /// The fields of a record, or an error if there are fewer than `min`.
    pub(super) fn at_least<'r>(
        &self,
        record: &'r Record,
        min: usize,
        what: &str,
    ) -> Result<&'r [Field]> {
        if record.fields.len() < min {
            return Err(self.error(
                record.line,
                format!(
                    "*{}: expected {what} ({min} fields at least), found {} field(s)",
                    self.name,
                    record.fields.len()
                ),
            ));
        }
        Ok(&record.fields)
    }
}

/// Fortran-style numbers too: `1.5d3`, `1.5D-3`.
pub(super) fn parse_float(text: &str) -> Option<f64> {
    text.parse::<f64>()
        .ok()
        .or_else(|| text.replace(['d', 'D'], "e").parse::<f64>().ok())
}

pub(super) fn split_fields(text: &str, line: usize, into: &mut Vec<Field>) {
    let body = text.strip_suffix(',').unwrap_or(text);
    for part in body.split(',') {
        into.push(Field {
            text: part.trim().to_string(),
            line,
        });
    }
}

pub(super) fn parse_keyword_line(text: &str) -> (String, Vec<(String, Option<String>)>) {
    let mut parts = text[1..].split(',');
    let name = normalize_name(parts.next().unwrap_or(""));
    let params = parts
        .filter(|p| !p.trim().is_empty())
        .map(|p| match p.split_once('=') {
            Some((key, value)) => (normalize_name(key), Some(value.trim().to_string())),
            None => (normalize_name(p), None),
        })
        .collect();
    (name, params)
}

/// Groups lines into keyword blocks, joining continuation lines.
pub(super) fn blocks(lines: &[RawLine]) -> Result<Vec<Block>> {
    let mut blocks: Vec<Block> = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let line = &lines[i];
        if line.text.starts_with('*') {
            let mut text = line.text.clone();
            // A keyword line ending in a comma continues on the next line.
            while text.ends_with(',') && i + 1 < lines.len() && !lines[i + 1].text.starts_with('*')
            {
                i += 1;
                text.push_str(&lines[i].text);
            }
            let (name, params) = parse_keyword_line(&text);
            blocks.push(Block {
                file: line.file.clone(),
                line: line.number,
                name,
                params,
                records: Vec::new(),
            });
            i += 1;
            continue;
        }
        let Some(block) = blocks.last_mut() else {
            return Err(Error::parse(
                line.file.to_string(),
                line.number,
                format!(
                    "expected a keyword line (starting with '*'), found '{}'",
                    line.text
                ),
            ));
        };
        let mut record = Record {
            line: line.number,
            fields: Vec::new(),
        };
        split_fields(&line.text, line.number, &mut record.fields);
        while lines[i].text.ends_with(',')
            && i + 1 < lines.len()
            && !lines[i + 1].text.starts_with('*')
        {
            i += 1;
            split_fields(&lines[i].text, lines[i].number, &mut record.fields);
        }
        block.records.push(record);
        i += 1;
    }
    Ok(blocks)
}

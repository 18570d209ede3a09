//! Encoding a [`RomFile`] into the bytes of the layout in [`super`] and decoding it back: the
//! section directory, alignment, the CRC-32, and every way a file can be short or corrupted.

use super::validate::inconsistent;
use super::*;

struct Section<'a> {
    tag: [u8; 4],
    element_size: usize,
    bytes: std::borrow::Cow<'a, [u8]>,
}

impl<'a> Section<'a> {
    fn borrowed<T: bytemuck::Pod>(tag: &[u8; 4], values: &'a [T]) -> Self {
        Section {
            tag: *tag,
            element_size: std::mem::size_of::<T>(),
            bytes: std::borrow::Cow::Borrowed(bytemuck::cast_slice(values)),
        }
    }

    fn owned<T: bytemuck::Pod>(tag: &[u8; 4], values: Vec<T>) -> Section<'static> {
        Section {
            tag: *tag,
            element_size: std::mem::size_of::<T>(),
            bytes: std::borrow::Cow::Owned(bytemuck::cast_slice(&values).to_vec()),
        }
    }
}

fn sections(rom: &RomFile) -> Vec<Section<'_>> {
    let skin = &rom.skin;
    let mut out = vec![
        Section::borrowed(b"NODE", &skin.node_ids),
        Section::borrowed(b"VPOS", skin.positions.as_flattened()),
        Section::borrowed(b"TRIS", skin.triangles.as_flattened()),
        Section::borrowed(b"REGN", &skin.region_labels),
    ];
    if let Some(uvs) = &skin.uvs {
        out.push(Section::borrowed(b"UVS0", uvs.as_flattened()));
    }
    if let Some(corners) = &skin.corner_uvs {
        out.push(Section::borrowed(b"UVCI", corners.indices.as_flattened()));
        out.push(Section::borrowed(b"UVCT", corners.table.as_flattened()));
    }
    if let Some(jpeg) = &skin.texture_jpeg {
        out.push(Section::borrowed(b"TJPG", jpeg));
    }
    out.push(Section::borrowed(b"LMRK", &skin.landmark_vertices));
    if !skin.thread_paths.is_empty() {
        let mut offsets = vec![0u32];
        let mut points = Vec::new();
        for path in &skin.thread_paths {
            points.extend_from_slice(path.as_flattened());
            offsets.push((points.len() / 3) as u32);
        }
        out.push(Section::owned(b"THRO", offsets));
        out.push(Section::owned(b"THRP", points));
    }
    out.push(Section::borrowed(b"MEAN", &rom.mean));
    out.push(Section::borrowed(b"MSCL", &rom.modes.scales));
    out.push(Section {
        tag: *b"MODE",
        element_size: rom.modes.data.encoding().element_size(),
        bytes: std::borrow::Cow::Borrowed(rom.modes.data.as_bytes()),
    });
    out.push(Section::borrowed(b"IKNT", &rom.interpolation.samples));
    out.push(Section::borrowed(b"ICOF", &rom.interpolation.coordinates));
    if !rom.interpolation.slopes.is_empty() {
        out.push(Section::borrowed(b"ISLP", &rom.interpolation.slopes));
    }
    out
}

fn align8(offset: usize) -> usize {
    offset.div_ceil(8) * 8
}

/// Writes a ROM to bytes (after checking it with [`RomFile::validate`]).
pub fn encode(rom: &RomFile) -> Result<Vec<u8>, RomError> {
    rom.validate()?;
    let header = serde_json::to_vec(&rom.header)
        .map_err(|e| RomError::Header(format!("cannot write the header: {e}")))?;
    let sections = sections(rom);
    let directory_offset = align8(FIXED_HEADER_LEN + header.len());
    let mut offset = align8(directory_offset + DIRECTORY_ENTRY_LEN * sections.len());
    let mut placed = Vec::with_capacity(sections.len());
    for section in &sections {
        placed.push(offset);
        offset = align8(offset + section.bytes.len());
    }
    let file_len = offset + CHECKSUM_LEN;

    let mut out = Vec::with_capacity(file_len);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    out.extend_from_slice(&(file_len as u64).to_le_bytes());
    out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    out.extend_from_slice(&(sections.len() as u32).to_le_bytes());
    out.extend_from_slice(&header);
    out.resize(directory_offset, 0);
    for (section, &at) in sections.iter().zip(&placed) {
        out.extend_from_slice(&section.tag);
        out.extend_from_slice(&(section.element_size as u32).to_le_bytes());
        out.extend_from_slice(&(at as u64).to_le_bytes());
        out.extend_from_slice(&(section.bytes.len() as u64).to_le_bytes());
    }
    for (section, &at) in sections.iter().zip(&placed) {
        out.resize(at, 0);
        out.extend_from_slice(&section.bytes);
    }
    out.resize(offset, 0);
    let checksum = crc32fast::hash(&out);
    out.extend_from_slice(&checksum.to_le_bytes());
    debug_assert_eq!(out.len(), file_len);
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Decoding

fn read_u32(bytes: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
}

fn read_u64(bytes: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&bytes[at..at + 8]);
    u64::from_le_bytes(b)
}

/// The fixed part of a file, readable without decoding the rest (for `rom info` on a damaged file).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Preamble {
    pub version: u32,
    pub file_len: u64,
    pub header_len: u32,
    pub section_count: u32,
}

/// Checks magic, version, length and checksum.
pub fn read_preamble(bytes: &[u8]) -> Result<Preamble, RomError> {
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        return Err(RomError::BadMagic);
    }
    let minimum = FIXED_HEADER_LEN + CHECKSUM_LEN;
    if bytes.len() < minimum {
        return Err(RomError::Truncated {
            expected: minimum as u64,
            actual: bytes.len() as u64,
        });
    }
    let version = read_u32(bytes, 8);
    if version != FORMAT_VERSION {
        return Err(RomError::UnsupportedVersion {
            found: version,
            supported: FORMAT_VERSION,
        });
    }
    let file_len = read_u64(bytes, 16);
    if file_len != bytes.len() as u64 {
        return Err(if file_len > bytes.len() as u64 {
            RomError::Truncated {
                expected: file_len,
                actual: bytes.len() as u64,
            }
        } else {
            RomError::TrailingBytes {
                expected: file_len,
                actual: bytes.len() as u64,
            }
        });
    }
    let body = bytes.len() - CHECKSUM_LEN;
    let stored = read_u32(bytes, body);
    let computed = crc32fast::hash(&bytes[..body]);
    if stored != computed {
        return Err(RomError::Checksum { stored, computed });
    }
    Ok(Preamble {
        version,
        file_len,
        header_len: read_u32(bytes, 24),
        section_count: read_u32(bytes, 28),
    })
}

struct Directory<'a> {
    bytes: &'a [u8],
    entries: Vec<([u8; 4], usize, usize, usize)>,
}

impl<'a> Directory<'a> {
    fn read(bytes: &'a [u8], preamble: &Preamble) -> Result<Self, RomError> {
        let body = bytes.len() - CHECKSUM_LEN;
        let header_end = FIXED_HEADER_LEN as u64 + preamble.header_len as u64;
        let directory_offset = header_end.div_ceil(8) * 8;
        let directory_end =
            directory_offset + DIRECTORY_ENTRY_LEN as u64 * preamble.section_count as u64;
        if directory_end > body as u64 {
            return Err(inconsistent(format!(
                "header ({} bytes) and section directory ({} sections) run past the end of the data ({body} bytes)",
                preamble.header_len, preamble.section_count
            )));
        }
        let mut entries: Vec<([u8; 4], usize, usize, usize)> = Vec::new();
        for i in 0..preamble.section_count as usize {
            let at = directory_offset as usize + i * DIRECTORY_ENTRY_LEN;
            let tag = [bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]];
            let element_size = read_u32(bytes, at + 4) as u64;
            let offset = read_u64(bytes, at + 8);
            let len = read_u64(bytes, at + 16);
            let name = tag_name(&tag);
            let end = offset.checked_add(len);
            if offset < directory_end || end.is_none_or(|e| e > body as u64) {
                return Err(inconsistent(format!(
                    "section {name} at bytes {offset}..+{len} lies outside the data area {directory_end}..{body}"
                )));
            }
            if offset % 8 != 0 || element_size == 0 || element_size > 8 || len % element_size != 0 {
                return Err(inconsistent(format!(
                    "section {name}: offset {offset}, element size {element_size}, length {len} are not aligned"
                )));
            }
            if entries.iter().any(|e| e.0 == tag) {
                return Err(inconsistent(format!("section {name} appears twice")));
            }
            entries.push((tag, element_size as usize, offset as usize, len as usize));
        }
        Ok(Directory { bytes, entries })
    }

    fn find(&self, tag: &[u8; 4]) -> Option<&([u8; 4], usize, usize, usize)> {
        self.entries.iter().find(|e| &e.0 == tag)
    }

    fn optional<T: bytemuck::Pod>(&self, tag: &[u8; 4]) -> Result<Option<Vec<T>>, RomError> {
        let Some(&(_, element_size, offset, len)) = self.find(tag) else {
            return Ok(None);
        };
        if element_size != std::mem::size_of::<T>() {
            return Err(inconsistent(format!(
                "section {} has elements of {element_size} bytes, {} expected",
                tag_name(tag),
                std::mem::size_of::<T>()
            )));
        }
        // The caller's buffer may have any alignment: copy rather than cast in place.
        let mut values = vec![T::zeroed(); len / element_size];
        bytemuck::cast_slice_mut::<T, u8>(&mut values)
            .copy_from_slice(&self.bytes[offset..offset + len]);
        Ok(Some(values))
    }

    fn required<T: bytemuck::Pod>(&self, tag: &[u8; 4]) -> Result<Vec<T>, RomError> {
        self.optional(tag)?.ok_or_else(|| {
            inconsistent(format!("the required section {} is missing", tag_name(tag)))
        })
    }

    fn element_size(&self, tag: &[u8; 4]) -> Option<usize> {
        self.find(tag).map(|e| e.1)
    }
}

fn tag_name(tag: &[u8; 4]) -> String {
    tag.iter()
        .map(|&b| {
            if b.is_ascii_graphic() || b == b' ' {
                b as char
            } else {
                '?'
            }
        })
        .collect()
}

fn triples<T: Copy + Default>(what: &str, flat: Vec<T>) -> Result<Vec<[T; 3]>, RomError> {
    if flat.len() % 3 != 0 {
        return Err(inconsistent(format!(
            "{what}: {} values is not a multiple of 3",
            flat.len()
        )));
    }
    Ok(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

fn read_threads(directory: &Directory, names: usize) -> Result<Vec<Vec<[f32; 3]>>, RomError> {
    let offsets: Vec<u32> = directory.optional(b"THRO")?.unwrap_or_else(|| vec![0]);
    let points = triples(
        "thread points (THRP)",
        directory.optional::<f32>(b"THRP")?.unwrap_or_default(),
    )?;
    if offsets.len() != names + 1 {
        return Err(inconsistent(format!(
            "thread offsets (THRO): {} values for {names} threads, {} expected",
            offsets.len(),
            names + 1
        )));
    }
    let ordered = offsets.windows(2).all(|w| w[0] <= w[1]);
    if offsets[0] != 0 || !ordered || *offsets.last().unwrap_or(&0) as usize != points.len() {
        return Err(inconsistent(format!(
            "thread offsets (THRO) {offsets:?} do not split {} thread points",
            points.len()
        )));
    }
    Ok(offsets
        .windows(2)
        .map(|w| points[w[0] as usize..w[1] as usize].to_vec())
        .collect())
}

fn pairs(what: &str, flat: Vec<f32>) -> Result<Vec<[f32; 2]>, RomError> {
    if flat.len() % 2 != 0 {
        return Err(inconsistent(format!(
            "{what}: {} values is not a multiple of 2",
            flat.len()
        )));
    }
    Ok(flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect())
}

fn read_uvs(directory: &Directory) -> Result<Option<Vec<[f32; 2]>>, RomError> {
    directory
        .optional::<f32>(b"UVS0")?
        .map(|flat| pairs("texture coordinates (UVS0)", flat))
        .transpose()
}

/// UVCI and UVCT come together; either alone is a damaged file, not an untextured one.
fn read_corner_uvs(directory: &Directory) -> Result<Option<CornerUvs>, RomError> {
    let indices = directory.optional::<u32>(b"UVCI")?;
    let table = directory.optional::<f32>(b"UVCT")?;
    match (indices, table) {
        (None, None) => Ok(None),
        (Some(indices), Some(table)) => Ok(Some(CornerUvs {
            indices: triples("corner texture coordinate indices (UVCI)", indices)?,
            table: pairs("corner texture coordinates (UVCT)", table)?,
        })),
        (Some(_), None) => Err(inconsistent(
            "section UVCI (corner texture coordinate indices) without its table UVCT",
        )),
        (None, Some(_)) => Err(inconsistent(
            "section UVCT (corner texture coordinates) without its indices UVCI",
        )),
    }
}

fn read_modes(directory: &Directory, encoding: ModeEncoding) -> Result<ModeData, RomError> {
    let found = directory.element_size(b"MODE");
    if found.is_some_and(|size| size != encoding.element_size()) {
        return Err(inconsistent(format!(
            "the header says the modes are {encoding:?}, section MODE has {}-byte elements",
            found.unwrap_or(0)
        )));
    }
    Ok(match encoding {
        ModeEncoding::I8 => ModeData::I8(directory.required(b"MODE")?),
        ModeEncoding::I16 => ModeData::I16(directory.required(b"MODE")?),
        ModeEncoding::F32 => ModeData::F32(directory.required(b"MODE")?),
    })
}

/// Reads a ROM from bytes. Never panics: every defect is a [`RomError`] that says what is wrong.
pub fn decode(bytes: &[u8]) -> Result<RomFile, RomError> {
    let preamble = read_preamble(bytes)?;
    let directory = Directory::read(bytes, &preamble)?;
    let header_bytes = &bytes[FIXED_HEADER_LEN..FIXED_HEADER_LEN + preamble.header_len as usize];
    let header: RomHeader = serde_json::from_slice(header_bytes)
        .map_err(|e| RomError::Header(format!("the JSON header cannot be read: {e}")))?;
    let skin = Skin {
        node_ids: directory.required(b"NODE")?,
        positions: triples("vertex positions (VPOS)", directory.required(b"VPOS")?)?,
        triangles: triples("triangles (TRIS)", directory.required(b"TRIS")?)?,
        region_labels: directory.required(b"REGN")?,
        uvs: read_uvs(&directory)?,
        corner_uvs: read_corner_uvs(&directory)?,
        texture_jpeg: directory.optional(b"TJPG")?,
        landmark_vertices: directory.required(b"LMRK")?,
        thread_paths: read_threads(&directory, header.threads.len())?,
    };
    let modes = Modes {
        scales: directory.required(b"MSCL")?,
        data: read_modes(&directory, header.modes.encoding)?,
    };
    let rom = RomFile {
        mean: directory.required(b"MEAN")?,
        modes,
        interpolation: InterpolationData {
            samples: directory.required(b"IKNT")?,
            coordinates: directory.required(b"ICOF")?,
            slopes: directory.optional(b"ISLP")?.unwrap_or_default(),
        },
        header,
        skin,
    };
    rom.validate()?;
    Ok(rom)
}

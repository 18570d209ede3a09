#![cfg(not(target_arch = "wasm32"))]
//! DICOM in, against the real tools: the sample CT (NIfTI) written as DICOM series by pydicom,
//! DCMTK and GDCM (tests/dicom/make_series.py) in explicit and implicit VR little endian,
//! deflate, JPEG lossless, JPEG 2000 lossless and RLE; axial, oblique, head-first and
//! feet-first; a multi-frame enhanced CT; a folder with three series; a zip; a DICOMDIR. Each
//! must read to the NIfTI's voxels in HU at the NIfTI's world coordinates (nibabel's affine).
//!
//! Needs python3 with numpy, nibabel and pydicom (`pip install numpy nibabel pydicom`) and the
//! Debian packages dcmtk and libgdcm-tools (`apt-get install -y dcmtk libgdcm-tools`); a missing
//! one fails the tests with that command. `./build.sh deps` installs them.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use facetwin::imaging::{self, samples};
use facetwin::mesh::ImageVolume;
use serde_json::Value;

/// The generated series and what each must read to.
struct Generated {
    dir: PathBuf,
    expected: Value,
    nifti: ImageVolume,
}

const TOOLS: [&str; 5] = ["gdcmconv", "dcmconv", "dcmcjpeg", "dcmcrle", "dcmmkdir"];

fn generated() -> &'static Generated {
    static GENERATED: OnceLock<Generated> = OnceLock::new();
    GENERATED.get_or_init(|| {
        let ct = samples::require(samples::CRANIUM_CT).unwrap();
        check_peers();
        // One folder under target/, written anew by each run (about 300 MB).
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("dicom_series");
        let _ = std::fs::remove_dir_all(&dir);
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/dicom/make_series.py");
        let out = Command::new("python3")
            .arg(&script)
            .arg(&ct)
            .arg(&dir)
            .output()
            .expect("python3 runs");
        assert!(
            out.status.success(),
            "{} failed:\n{}{}",
            script.display(),
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        let text = std::fs::read_to_string(dir.join("expected.json")).unwrap();
        let expected: Value = serde_json::from_str(&text).unwrap();
        let nifti = imaging::read_nifti_volume(&ct).unwrap();
        Generated {
            dir,
            expected,
            nifti,
        }
    })
}

/// python3 with numpy, nibabel and pydicom, and the DCMTK and GDCM tools, or a failure naming
/// the install command.
fn check_peers() {
    let python = Command::new("python3")
        .args(["-c", "import numpy, nibabel, pydicom"])
        .output();
    assert!(
        python.as_ref().is_ok_and(|o| o.status.success()),
        "the DICOM tests need python3 with numpy, nibabel and pydicom: `pip install numpy nibabel pydicom` ({:?})",
        python.map(|o| String::from_utf8_lossy(&o.stderr).to_string())
    );
    let missing: Vec<&str> = TOOLS
        .into_iter()
        .filter(|t| {
            !Command::new("sh")
                .args(["-c", &format!("command -v {t}")])
                .output()
                .is_ok_and(|o| o.status.success())
        })
        .collect();
    assert!(
        missing.is_empty(),
        "the DICOM tests need {missing:?}: `apt-get install -y dcmtk libgdcm-tools` (./build.sh deps)"
    );
}

fn matrix(v: &Value) -> [[f64; 4]; 4] {
    std::array::from_fn(|r| std::array::from_fn(|c| v[r][c].as_f64().unwrap()))
}

fn case(name: &str) -> &'static Value {
    let c = &generated().expected["cases"][name];
    assert!(c.is_object(), "make_series.py wrote no case {name}");
    c
}

/// Reads one case and checks every voxel against the NIfTI through the world: placed by the
/// read volume's affine, the voxel centre lands (through the case's expected affine) on a NIfTI
/// voxel centre, within `tol_mm`, holding the same HU. Returns the largest distance (mm).
fn check_case(name: &str, series: Option<&str>) -> f64 {
    let g = generated();
    let c = case(name);
    let path = PathBuf::from(c["path"].as_str().unwrap());
    let read = imaging::read_dicom(&path, series).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(read.series_uid, c["series_uid"].as_str().unwrap(), "{name}");
    assert_eq!(
        read.transfer_syntaxes,
        vec![c["transfer_syntax"].as_str().unwrap().to_string()],
        "{name}: the transfer syntax the tools wrote"
    );
    let every_k = c["every_kth_slice"].as_u64().unwrap_or(1) as usize;
    let expected = ImageVolume::new(
        [
            g.nifti.dims[0],
            g.nifti.dims[1],
            g.nifti.dims[2].div_ceil(every_k),
        ],
        matrix(&c["affine_ras"]),
        facetwin::mesh::VoxelData::I16(vec![
            0;
            g.nifti.dims[0]
                * g.nifti.dims[1]
                * g.nifti.dims[2].div_ceil(every_k)
        ]),
    )
    .unwrap();
    let v = &read.volume;
    assert_eq!(
        v.dims.iter().product::<usize>(),
        expected.dims.iter().product::<usize>(),
        "{name}: voxel count"
    );
    let mut worst_mm = 0.0f64;
    for k in 0..v.dims[2] {
        for j in 0..v.dims[1] {
            for i in 0..v.dims[0] {
                let w = v.voxel_to_world([i as f64, j as f64, k as f64]);
                let o = expected.world_to_voxel(w).map(|x| x.round());
                let centre = expected.voxel_to_world(o);
                let d = (0..3)
                    .map(|a| (w[a] - centre[a]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                worst_mm = worst_mm.max(d);
                let [oi, oj, ok] = o.map(|x| x as usize);
                assert!(
                    (0..3).all(|a| o[a] >= 0.0 && (o[a] as usize) < expected.dims[a]),
                    "{name}: voxel ({i}, {j}, {k}) lands outside the CT at {o:?}"
                );
                let want = g.nifti.value(oi, oj, ok * every_k, 0);
                let got = v.value(i, j, k, 0);
                assert!(
                    got == want,
                    "{name}: voxel ({i}, {j}, {k}) holds {got} HU, the CT {want} HU at ({oi}, {oj}, {})",
                    ok * every_k
                );
            }
        }
    }
    println!(
        "{name}: {} ({:?}), {:?} voxels, all equal in HU; world positions within {worst_mm:.2e} mm; warnings {:?}",
        c["transfer_syntax"].as_str().unwrap(),
        imaging::dicom::syntax_name(c["transfer_syntax"].as_str().unwrap()),
        v.dims,
        read.warnings
    );
    // DS strings of 6 decimals (mm) and 10 (direction cosines) over a 245 mm field: measured
    // up to 6e-6 mm.
    assert!(
        worst_mm < 1e-4,
        "{name}: world positions off by {worst_mm} mm"
    );
    worst_mm
}

#[test]
fn nifti_reads_with_nibabels_affine() {
    let g = generated();
    let nib = matrix(&g.expected["nibabel_affine"]);
    for (r, (ours, theirs)) in g.nifti.affine.iter().zip(&nib).enumerate() {
        for (c, (a, b)) in ours.iter().zip(theirs).enumerate() {
            assert!(
                (a - b).abs() < 1e-9,
                "affine [{r}][{c}]: facetwin {a} nibabel {b}"
            );
        }
    }
}

#[test]
fn uncompressed_series_from_pydicom_and_dcmtk() {
    for name in [
        "explicit_le",
        "implicit_le",
        "dcmtk_implicit_le",
        "dcmtk_deflate",
    ] {
        check_case(name, None);
    }
}

#[test]
fn compressed_series_from_dcmtk_and_gdcm() {
    for name in [
        "dcmtk_jpeg_lossless",
        "dcmtk_rle",
        "gdcm_jpeg_lossless",
        "gdcm_j2k_lossless",
        "gdcm_rle",
    ] {
        check_case(name, None);
    }
}

#[test]
fn oblique_and_feet_first_land_at_the_ct_world_positions() {
    for name in ["oblique", "feet_first"] {
        check_case(name, None);
    }
}

#[test]
fn multiframe_enhanced_ct() {
    check_case("multiframe", None);
}

#[test]
fn several_series_choose_the_full_ct_or_the_one_asked_for() {
    check_case("mixed", None);
    let b = case("mixed_series_b")["series_uid"].as_str().unwrap();
    check_case("mixed_series_b", Some(b));
    let path = PathBuf::from(case("mixed")["path"].as_str().unwrap());
    let e = imaging::read_dicom(&path, Some("1.2.3.999"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no series 1.2.3.999") && e.contains(b), "{e}");
}

#[test]
fn zip_and_dicomdir() {
    check_case("zip", None);
    check_case("dicomdir", None);
}

#[test]
fn read_volume_takes_nifti_and_every_dicom_form() {
    let g = generated();
    for name in ["explicit_le", "zip", "dicomdir", "multiframe"] {
        let path = case(name)["path"].as_str().unwrap();
        let v = imaging::read_volume(path).unwrap();
        assert_eq!(v.dims, g.nifti.dims, "{name}");
    }
    let ct = samples::require(samples::CRANIUM_CT).unwrap();
    assert_eq!(imaging::read_volume(&ct).unwrap().affine, g.nifti.affine);
}

/// A few slices of the explicit series copied into a fresh folder.
fn some_slices(name: &str, numbers: &[usize]) -> PathBuf {
    let g = generated();
    let dir = g.dir.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    for n in numbers {
        let file = format!("slice_{n:04}.dcm");
        std::fs::copy(g.dir.join("explicit").join(&file), dir.join(&file)).unwrap();
    }
    dir
}

#[test]
fn a_missing_slice_is_an_error_naming_the_file() {
    let dir = some_slices("gap", &[1, 2, 4, 5]);
    let e = imaging::read_dicom(&dir, None).unwrap_err().to_string();
    assert!(
        e.contains("slice_0002.dcm") && e.contains("uneven spacing"),
        "{e}"
    );
}

#[test]
fn jpeg_ls_is_an_error_naming_the_file_and_the_conversion() {
    let dir = some_slices("jpegls_src", &[1]);
    let out = generated().dir.join("jpegls");
    std::fs::create_dir_all(&out).unwrap();
    let target = out.join("slice_0001.dcm");
    let status = Command::new("gdcmconv")
        .args(["--jpegls", "-i"])
        .arg(dir.join("slice_0001.dcm"))
        .arg("-o")
        .arg(&target)
        .status()
        .unwrap();
    assert!(status.success());
    let e = imaging::read_dicom(&out, None).unwrap_err().to_string();
    assert!(
        e.contains("slice_0001.dcm") && e.contains("JPEG-LS") && e.contains("gdcmconv --raw"),
        "{e}"
    );
}

/// `facetwin model fit --ct` on a JPEG-lossless DICOM series (DCMTK) gives the model it gives on
/// the NIfTI: the same voxels in the same places make the same fit (surface method, the
/// resolution-1 generic model).
#[test]
fn model_fit_from_dicom_equals_the_fit_from_nifti() {
    let g = generated();
    let work = g.dir.join("fit");
    std::fs::create_dir_all(&work).unwrap();
    let run = |args: &[&std::ffi::OsStr]| {
        let out = Command::new(env!("CARGO_BIN_EXE_facetwin"))
            .args(args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "facetwin {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let generic = work.join("generic.json");
    run(&[
        "model".as_ref(),
        "generic".as_ref(),
        "--out".as_ref(),
        generic.as_os_str(),
    ]);
    let ct = samples::require(samples::CRANIUM_CT).unwrap();
    let dicom = PathBuf::from(case("dcmtk_jpeg_lossless")["path"].as_str().unwrap());
    let mut fitted = Vec::new();
    for (name, input) in [("nifti", ct.as_path()), ("dicom", dicom.as_path())] {
        let out = work.join(format!("fit_{name}.json"));
        run(&[
            "model".as_ref(),
            "fit".as_ref(),
            "--model".as_ref(),
            generic.as_os_str(),
            "--ct".as_ref(),
            input.as_os_str(),
            "--method".as_ref(),
            "surface".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
        ]);
        fitted.push(facetwin::mesh::FaceModel::load(&out).unwrap());
    }
    let (a, b) = (&fitted[0].mesh.positions, &fitted[1].mesh.positions);
    assert_eq!(a.len(), b.len());
    let worst = a
        .iter()
        .zip(b)
        .map(|(p, q)| (0..3).map(|k| (p[k] - q[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    println!(
        "fit from DICOM vs NIfTI: {} nodes, largest difference {worst:e} mm",
        a.len()
    );
    assert!(worst <= 1e-6, "the fits differ by {worst} mm");
}

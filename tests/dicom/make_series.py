#!/usr/bin/env python3
"""Writes DICOM series of one NIfTI CT with pydicom, DCMTK and GDCM, for tests/dicom.rs.

    make_series.py CT.nii.gz OUT_DIR

Every series holds the NIfTI's voxels in HU. `OUT_DIR/expected.json` lists, for each case, the
folder (or file) to read, its SeriesInstanceUID and the RAS affine (4 x 4, mm) that maps the
NIfTI's voxel indices to where that series puts them: nibabel's affine of the NIfTI, or that
affine rotated for the oblique case. A reader is right when every voxel it returns, placed in the
world by its own affine, lands on a NIfTI voxel centre (through the expected affine) with the
same value.

DICOM positions are LPS; NIfTI (and facetwin) are RAS: LPS = diag(-1, -1, 1) RAS.
Needs python3 with numpy, nibabel and pydicom, and the tools dcmconv, dcmcjpeg, dcmcrle,
dcmmkdir (DCMTK) and gdcmconv (GDCM).
"""

import json
import os
import shutil
import subprocess
import sys
import zipfile

import nibabel
import numpy as np
import pydicom
from pydicom.dataset import FileDataset, FileMetaDataset
from pydicom.sequence import Sequence
from pydicom.uid import (
    CTImageStorage,
    EnhancedCTImageStorage,
    ExplicitVRLittleEndian,
    ImplicitVRLittleEndian,
    MRImageStorage,
    generate_uid,
)

LPS = np.diag([-1.0, -1.0, 1.0])
ROOT = "1.2.826.0.1.3680043.10.1492."  # a fixed prefix keeps the UIDs valid and readable


def ds_text(values, digits):
    """DICOM DS strings (16 characters at most each)."""
    out = []
    for v in values:
        s = f"{v:.{digits}f}".rstrip("0").rstrip(".")
        out.append("0" if s in ("-0", "") else s)
    return out


def geometry(affine, k):
    """ImageOrientationPatient, ImagePositionPatient (LPS) and PixelSpacing of slice k."""
    cols = affine[:3, :3]
    si, sj = np.linalg.norm(cols[:, 0]), np.linalg.norm(cols[:, 1])
    row_dir = LPS @ (cols[:, 0] / si)  # along increasing column index
    col_dir = LPS @ (cols[:, 1] / sj)  # along increasing row index
    ipp = LPS @ (affine @ np.array([0.0, 0.0, k, 1.0]))[:3]
    return (
        ds_text(list(row_dir) + list(col_dir), 10),
        ds_text(ipp, 6),
        ds_text([sj, si], 8),
    )


def base_dataset(path, sop_class, syntax, series_uid, modality="CT"):
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = sop_class
    meta.MediaStorageSOPInstanceUID = generate_uid(ROOT)
    meta.TransferSyntaxUID = syntax
    meta.ImplementationClassUID = ROOT + "1"
    ds = FileDataset(path, {}, file_meta=meta, preamble=b"\0" * 128)
    ds.SOPClassUID = sop_class
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.StudyInstanceUID = ROOT + "100"
    ds.SeriesInstanceUID = series_uid
    ds.FrameOfReferenceUID = ROOT + "101"
    ds.Modality = modality
    ds.PatientName = "Facetwin^Test"
    ds.PatientID = "FT0001"
    ds.PatientBirthDate = ""
    ds.PatientSex = "O"
    ds.StudyDate = "20240101"
    ds.StudyTime = "120000"
    ds.StudyID = "1"
    ds.AccessionNumber = ""
    ds.ReferringPhysicianName = ""
    ds.SeriesNumber = 1
    ds.Manufacturer = "facetwin tests"
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated = 16
    ds.BitsStored = 16
    ds.HighBit = 15
    return ds


def store(hu, unsigned):
    """Stored values and (slope, intercept): unsigned with intercept -1024 like most scanners,
    or signed HU with intercept 0."""
    if unsigned:
        return (hu.astype(np.int32) + 1024).astype(np.uint16), 0
    return hu.astype(np.int16), 1


def write_slices(out, affine, hu, series_uid, syntax, unsigned=True, reverse=False,
                 position="HFS", names="slice_{:04d}.dcm", modality="CT"):
    """One file per slice k; the pixel rows are j, the columns i. `reverse` numbers the slices
    from the last (feet-first order of acquisition)."""
    os.makedirs(out, exist_ok=True)
    nz = hu.shape[2]
    stored, signed = store(hu, unsigned)
    for k in range(nz):
        number = nz - k if reverse else k + 1
        path = os.path.join(out, names.format(number))
        sop = MRImageStorage if modality == "MR" else CTImageStorage
        ds = base_dataset(path, sop, syntax, series_uid, modality)
        iop, ipp, spacing = geometry(affine, k)
        ds.PatientPosition = position
        ds.InstanceNumber = number
        ds.ImageOrientationPatient = iop
        ds.ImagePositionPatient = ipp
        ds.PixelSpacing = spacing
        ds.SliceThickness = ds_text([np.linalg.norm(affine[:3, 2])], 6)[0]
        ds.Rows, ds.Columns = hu.shape[1], hu.shape[0]
        ds.PixelRepresentation = signed
        ds.RescaleIntercept = "-1024" if unsigned else "0"
        ds.RescaleSlope = "1"
        ds.RescaleType = "HU"
        ds.ImageType = ["ORIGINAL", "PRIMARY", "AXIAL"]
        ds.KVP = "120"
        ds.PixelData = np.ascontiguousarray(stored[:, :, k].T).tobytes()
        ds.save_as(path, enforce_file_format=True)


def write_multiframe(path, affine, hu, series_uid):
    """One enhanced CT file: shared pixel measures, orientation and rescale; a plane position
    per frame."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    ds = base_dataset(path, EnhancedCTImageStorage, ExplicitVRLittleEndian, series_uid)
    stored, signed = store(hu, True)
    nz = hu.shape[2]
    iop, _, spacing = geometry(affine, 0)
    ds.InstanceNumber = 1
    ds.Rows, ds.Columns = hu.shape[1], hu.shape[0]
    ds.PixelRepresentation = signed
    ds.NumberOfFrames = nz
    measures = pydicom.Dataset()
    measures.PixelSpacing = spacing
    measures.SliceThickness = ds_text([np.linalg.norm(affine[:3, 2])], 6)[0]
    orientation = pydicom.Dataset()
    orientation.ImageOrientationPatient = iop
    transform = pydicom.Dataset()
    transform.RescaleIntercept = "-1024"
    transform.RescaleSlope = "1"
    transform.RescaleType = "HU"
    shared = pydicom.Dataset()
    shared.PixelMeasuresSequence = Sequence([measures])
    shared.PlaneOrientationSequence = Sequence([orientation])
    shared.PixelValueTransformationSequence = Sequence([transform])
    ds.SharedFunctionalGroupsSequence = Sequence([shared])
    frames = []
    for k in range(nz):
        position = pydicom.Dataset()
        position.ImagePositionPatient = geometry(affine, k)[1]
        frame = pydicom.Dataset()
        frame.PlanePositionSequence = Sequence([position])
        frames.append(frame)
    ds.PerFrameFunctionalGroupsSequence = Sequence(frames)
    ds.PixelData = np.ascontiguousarray(np.transpose(stored, (2, 1, 0))).tobytes()
    ds.save_as(path, enforce_file_format=True)


def convert_each(src, dst, command):
    """Runs `command + [in, out]` on every file of src into dst (same names)."""
    os.makedirs(dst, exist_ok=True)
    for name in sorted(os.listdir(src)):
        cmd = command(os.path.join(src, name), os.path.join(dst, name))
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def transfer_syntax(path):
    if os.path.isdir(path):
        path = os.path.join(path, sorted(os.listdir(path))[0])
    return str(pydicom.dcmread(path, stop_before_pixels=True)
               .file_meta.TransferSyntaxUID)


def rotation(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    a = np.radians(degrees)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


def main():
    nifti_path, out = sys.argv[1], sys.argv[2]
    image = nibabel.load(nifti_path)
    hu = np.asarray(image.get_fdata(), dtype=np.float64)
    assert np.all(hu == np.round(hu)), "the CT's HU are integers"
    hu = hu.astype(np.int32)
    affine = image.affine.astype(np.float64)
    nx, ny, nz = hu.shape
    cases = {}

    def case(name, path, uid, expected, syntax=None):
        cases[name] = {"path": path, "series_uid": uid, "affine_ras": expected.tolist(),
                       "transfer_syntax": syntax or transfer_syntax(path)}

    # pydicom: explicit and implicit VR little endian, head-first.
    explicit = os.path.join(out, "explicit")
    write_slices(explicit, affine, hu, ROOT + "1.1", ExplicitVRLittleEndian)
    case("explicit_le", explicit, ROOT + "1.1", affine)
    implicit = os.path.join(out, "implicit")
    write_slices(implicit, affine, hu, ROOT + "1.2", ImplicitVRLittleEndian, unsigned=False)
    case("implicit_le", implicit, ROOT + "1.2", affine)

    # Feet-first: slices numbered from the head down, rows mirrored (the columns run to the
    # patient's left): the same voxels in the same places, in another index order.
    mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
    mirror[0, 3] = nx - 1
    ff = os.path.join(out, "feet_first")
    write_slices(ff, affine @ mirror, hu[::-1, :, :], ROOT + "1.3", ExplicitVRLittleEndian,
                 reverse=True, position="FFS")
    case("feet_first", ff, ROOT + "1.3", affine)

    # Oblique: the voxels kept, the frame rotated 20 degrees about an oblique axis through the
    # volume's centre; the expected affine is that rotation after the NIfTI's.
    centre = affine @ np.array([(nx - 1) / 2, (ny - 1) / 2, (nz - 1) / 2, 1.0])
    turn = np.eye(4)
    turn[:3, :3] = rotation([1.0, 0.4, 0.2], 20.0)
    turn[:3, 3] = centre[:3] - turn[:3, :3] @ centre[:3]
    oblique = os.path.join(out, "oblique")
    write_slices(oblique, turn @ affine, hu, ROOT + "1.4", ExplicitVRLittleEndian)
    case("oblique", oblique, ROOT + "1.4", turn @ affine)

    # DCMTK: implicit (dcmconv), JPEG lossless SV1 (dcmcjpeg), RLE (dcmcrle), deflate (dcmconv).
    for name, folder, command in [
        ("dcmtk_implicit_le", "dcmtk_implicit", lambda i, o: ["dcmconv", "+ti", i, o]),
        ("dcmtk_jpeg_lossless", "dcmtk_jpeg", lambda i, o: ["dcmcjpeg", "+e1", i, o]),
        ("dcmtk_rle", "dcmtk_rle", lambda i, o: ["dcmcrle", i, o]),
        ("dcmtk_deflate", "dcmtk_deflate", lambda i, o: ["dcmconv", "+td", i, o]),
    ]:
        convert_each(explicit, os.path.join(out, folder), command)
        case(name, os.path.join(out, folder), ROOT + "1.1", affine)

    # GDCM: JPEG lossless, JPEG 2000 lossless, RLE, on the oblique series.
    for name, folder, flag in [
        ("gdcm_jpeg_lossless", "gdcm_jpeg", "--jpeg"),
        ("gdcm_j2k_lossless", "gdcm_j2k", "--j2k"),
        ("gdcm_rle", "gdcm_rle", "--rle"),
    ]:
        convert_each(oblique, os.path.join(out, folder),
                     lambda i, o, f=flag: ["gdcmconv", f, "-i", i, "-o", o])
        case(name, os.path.join(out, folder), ROOT + "1.4", turn @ affine)

    # One enhanced CT multi-frame file.
    multi = os.path.join(out, "multiframe", "enhanced_ct.dcm")
    write_multiframe(multi, affine, hu, ROOT + "1.5")
    case("multiframe", multi, ROOT + "1.5", affine)

    # A folder with three series in nested folders: the CT with all slices, a CT of every
    # fourth slice, an MR with more files than either (tiny, 8 x 8). The full CT is chosen.
    mixed = os.path.join(out, "mixed")
    shutil.copytree(explicit, os.path.join(mixed, "a", "full"))
    thin = affine.copy()
    thin[:3, 2] *= 4
    write_slices(os.path.join(mixed, "b"), thin, hu[:, :, ::4], ROOT + "1.6",
                 ExplicitVRLittleEndian)
    small = np.zeros((8, 8, nz + 20), dtype=np.int32)
    write_slices(os.path.join(mixed, "c", "mr"), affine, small, ROOT + "1.7",
                 ExplicitVRLittleEndian, modality="MR")
    case("mixed", mixed, ROOT + "1.1", affine, ExplicitVRLittleEndian)
    cases["mixed_series_b"] = dict(cases["mixed"], series_uid=ROOT + "1.6",
                                   affine_ras=thin.tolist(), every_kth_slice=4)

    # A zip of the explicit series, in a folder inside the archive.
    archive = os.path.join(out, "series.zip")
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as z:
        for name in sorted(os.listdir(explicit)):
            z.write(os.path.join(explicit, name), os.path.join("CT", name))
    case("zip", archive, ROOT + "1.1", affine, ExplicitVRLittleEndian)

    # A DICOMDIR (DCMTK's dcmmkdir) over ISO 9660 names, with a stray series not in it.
    media = os.path.join(out, "dicomdir")
    os.makedirs(os.path.join(media, "DICOM"))
    for n, name in enumerate(sorted(os.listdir(explicit))):
        shutil.copy(os.path.join(explicit, name), os.path.join(media, "DICOM", f"IM{n:06d}"))
    subprocess.run(["dcmmkdir", "--recurse", "+id", media, "+D",
                    os.path.join(media, "DICOMDIR"), "DICOM"],
                   check=True, cwd=media, stdout=subprocess.DEVNULL)
    case("dicomdir", os.path.join(media, "DICOMDIR"), ROOT + "1.1", affine,
         ExplicitVRLittleEndian)

    summary = {"nifti": nifti_path, "nibabel_affine": affine.tolist(),
               "shape": [nx, ny, nz], "cases": cases}
    with open(os.path.join(out, "expected.json"), "w") as f:
        json.dump(summary, f, indent=1)
    for name, c in cases.items():
        print(f"{name}: {c['transfer_syntax']} {c['path']}")


if __name__ == "__main__":
    main()

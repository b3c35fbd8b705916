"""The Rust OpenCRG reader (``halfcar_env::road::crg``) against the OpenCRG C library itself.

``pycrg`` bundles the OpenCRG C library; ``halfcar-env crg-eval --file F`` evaluates our reader
at the ``u v`` lines of stdin. Both must agree within 1e-9 m at thousands of points per file: at
grid points and between them, and at v inside, on, just beyond and far beyond the borders.

What is compared: ``crgEvaluv2z`` with the library's default contact point options (border mode
"keep" in u and v) on the data as stored, with NaNs filled as OpenCRG's default modifier
``GRID_NAN_MODE = keep last`` does, and without the default modifiers' repositioning (which moves
the start of the reference line to z = 0): ``DataSet.open(path, apply_modifiers=False)``, then only
the NaN modifier applied. The reader's module documentation says why.

Self-contained (no fixture of conftest.py), so it also runs with ``--noconftest``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

pycrg = pytest.importorskip("pycrg", reason="pycrg (the OpenCRG C library for Python) is not installed")

TOL = 1e-9  # m
ROOT = Path(__file__).resolve().parents[2]
ROADS = ROOT.parent / "shared" / "roads"
if not ROADS.is_dir():  # a checkout without the shared folder: the copies in testdata/
    ROADS = ROOT / "testdata" / "roads"


def _binary() -> str:
    found = os.environ.get("HALFCAR_ENV_BIN") or shutil.which("halfcar-env")
    if not found:
        for profile in ("debug", "release"):
            candidate = ROOT / "target" / profile / "halfcar-env"
            if candidate.exists():
                found = str(candidate)
                break
    assert found, "set HALFCAR_ENV_BIN to the halfcar-env binary (cargo build -p halfcar-env)"
    return found


def ours(path: Path, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    text = "".join(f"{float(a)!r} {float(b)!r}\n" for a, b in zip(u, v))
    out = subprocess.run(
        [_binary(), "crg-eval", "--file", str(path)],
        input=text,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    z = np.array([float(x) for x in out.stdout.split()])
    assert z.size == u.size
    return z


def library(path: Path, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    dataset = pycrg.DataSet.open(str(path), apply_modifiers=False)
    try:
        dataset.modifier_remove_all()
        dataset.modifier_set_int(pycrg.MOD_GRID_NAN_MODE, pycrg.GRID_NAN_KEEP_LAST)
        dataset.modifiers_apply()
        cp = dataset.create_contact_point()
        return np.asarray(cp.uv_to_z_many(u, v), dtype=float)
    finally:
        dataset.close()


def points(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Every cross section and 3000 random u, along 11 lines of v around and beyond the borders,
    plus 5000 random (u, v) with v up to 1 m beyond either border."""
    with pycrg.DataSet.open(str(path), apply_modifiers=False) as dataset:
        (u0, u1), (v0, v1) = dataset.u_range(), dataset.v_range()
        du, dv = dataset.increments()
    dv = dv or (v1 - v0) / 10
    rng = np.random.default_rng(20261217)
    n = round((u1 - u0) / du)
    us = np.concatenate([u0 + du * np.arange(n + 1), rng.uniform(u0, u1, 3000), [u0, u1, u1 - 1e-12]])
    us = np.clip(us, u0, u1)
    vs = [v0 - 0.5, v0 - 1e-9, v0, v0 + 1e-9, v0 + 0.3 * dv, 0.0, 0.5 * (v0 + v1) + 0.37 * dv, v1 - 1e-9, v1]
    vs += [v1 + 1e-12, v1 + 0.7]
    u = np.concatenate([np.tile(us, len(vs)), rng.uniform(u0, u1, 5000)])
    v = np.concatenate([np.repeat(vs, us.size), rng.uniform(v0 - 1, v1 + 1, 5000)])
    return u, v


def synthetic(tmp: Path) -> list[Path]:
    """Files with slope and banking channels (pycrg's writer, all four formats), NaNs at the
    borders and inside, a curved reference line, positioned long sections, and a hand-written
    text file with constant slope, banking and both reference line end elevations."""
    rng = np.random.default_rng(7)
    nu = 41
    v = np.linspace(-1.0, 1.5, 6)
    z = rng.normal(0.0, 0.01, (nu, v.size))
    z[:3, 0] = np.nan
    z[5:9, -1] = np.nan
    z[10, :2] = np.nan
    slope = 0.02 * np.sin(np.arange(nu) / 5.0)
    bank = 0.03 * np.cos(np.arange(nu) / 7.0)
    phi = 0.1 + 0.002 * np.arange(nu - 1)
    files = []
    for fmt in ("KRBI", "KDBI", "LRFI", "LDFI"):
        path = tmp / f"slope_bank_{fmt}.crg"
        pycrg.write(path, z, 0.25, v, phi, u0=3.0, z0=1.5, slope=slope, banking=bank, fmt=fmt)
        files.append(path)
    # long sections at irregular positions
    vp = np.array([-1.2, -0.4, 0.0, 0.25, 1.1])
    path = tmp / "positions_KDBI.crg"
    pycrg.write(path, rng.normal(0.0, 0.02, (30, vp.size)), 0.1, vp, 0.0, slope=0.01, banking=-0.02, fmt="KDBI")
    files.append(path)
    # by hand: constant slope and banking, start and end z (backward/forward integration)
    rows = rng.normal(0.0, 0.01, (12, 4))
    lines = [
        "$CT",
        "hand-written LDFI test file",
        "$",
        "$ROAD_CRG",
        "reference_line_start_u   = 100.0",
        "reference_line_end_u     = 105.5",
        "reference_line_increment = 0.5",
        "long_section_v_right     = -0.9",
        "long_section_v_left      = 0.9",
        "long_section_v_increment = 0.6",
        "reference_line_start_s   = 0.04",
        "reference_line_end_s     = 0.04",
        "reference_line_start_b   = 0.015",
        "reference_line_end_b     = 0.015",
        "reference_line_start_z   = 10.0",
        "reference_line_end_z     = 10.25  ! not 10.22: the library blends both integrations",
        "$",
        "$KD_DEFINITION",
        "#:LDFI",
        *(f"D:long section {i + 1},m" for i in range(4)),
        "$",
        "$" * 80,
        *("".join(f"{x:20.12e}" for x in row) for row in rows),
    ]
    path = tmp / "hand_LDFI.crg"
    path.write_text("\n".join(lines) + "\n")
    files.append(path)
    return files


def compare(path: Path) -> tuple[float, int]:
    u, v = points(path)
    a, b = ours(path, u, v), library(path, u, v)
    assert not np.isnan(b).any(), f"{path.name}: the library returned NaN"
    assert not np.isnan(a).any(), f"{path.name}: the reader returned NaN"
    d = np.abs(a - b)
    i = int(np.argmax(d))
    assert d[i] <= TOL, f"{path.name}: |dz| = {d[i]:.3e} at u = {u[i]!r}, v = {v[i]!r}: ours {a[i]!r}, C {b[i]!r}"
    return float(d.max()), int(u.size)


@pytest.mark.parametrize("name", ["belgian_block.crg", "handmade_straight.crg"])
def test_sample_files_match_the_c_library(name: str) -> None:
    worst, n = compare(ROADS / name)
    print(f"{name}: {n} points, max |dz| = {worst:.3e} m")


def test_synthetic_files_with_slope_and_banking_match_the_c_library(tmp_path: Path) -> None:
    for path in synthetic(tmp_path):
        worst, n = compare(path)
        print(f"{path.name}: {n} points, max |dz| = {worst:.3e} m")


def test_slope_and_banking_matter(tmp_path: Path) -> None:
    """The synthetic files are not trivially flat: slope and banking move z by centimetres."""
    path = synthetic(tmp_path)[0]
    u = np.array([3.0, 13.0, 13.0])
    v = np.array([0.0, 0.0, 1.5])
    z = ours(path, u, v)
    assert abs(z[1] - z[0]) > 0.01  # the slope
    assert abs(z[2] - z[1]) > 0.01  # the banking


def test_refused_file_names_the_feature(tmp_path: Path) -> None:
    src = (ROADS / "handmade_straight.crg").read_bytes()
    path = tmp_path / "mods.crg"
    path.write_bytes(src.replace(b"$ROAD_CRG ", b"$ROAD_CRG_MODS\nscale_z_grid = 2\n$\n$ROAD_CRG ", 1))
    out = subprocess.run(
        [_binary(), "crg-eval", "--file", str(path)], input="", capture_output=True, text=True, check=False
    )
    assert out.returncode != 0
    assert "mods.crg: unsupported OpenCRG feature $ROAD_CRG_MODS" in out.stderr, out.stderr


@pytest.mark.parametrize("name", ["belgian_block.crg", "handmade_straight.crg"])
def test_default_modifiers_only_move_the_road_to_z_0_at_the_start(name: str, tmp_path: Path) -> None:
    """What the reader leaves out: pycrg's default ``open`` applies OpenCRG's default modifiers,
    which (besides the NaN fill the reader does) shift every elevation so that the reference line
    starts at z = 0. The difference is that one constant, z(u_start, 0)."""
    files = [ROADS / name, *synthetic(tmp_path)[:1]]
    for path in files:
        u, v = points(path)
        a = ours(path, u, v)
        with pycrg.RoadSurface.open(str(path)) as road:
            b = np.asarray(road.uv_to_z_many(u, v), dtype=float)
        with pycrg.DataSet.open(str(path), apply_modifiers=False) as dataset:
            u0 = dataset.u_range()[0]
        shift = ours(path, np.array([u0]), np.array([0.0]))[0]
        assert np.max(np.abs(a - b - shift)) <= TOL, path.name

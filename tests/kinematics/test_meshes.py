"""Link meshes: the committed GLBs load with one coloured mesh per body, regenerate byte for byte, and sit
in their bodies' frames."""

from pathlib import Path

import numpy as np
import pytest

from console.cli import main
from console.kinematics import master, meshes, slave

ASSETS = Path(__file__).resolve().parents[2] / "assets"


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory):
    out = tmp_path_factory.mktemp("assets")
    assert main(["assets", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize(
    ("name", "bodies"), [(meshes.SLAVE_GLB, slave.LINK_NAMES), (meshes.MASTER_GLB, master.LINK_NAMES)]
)
def test_glb_files_load_with_one_coloured_mesh_per_body(name, bodies):
    loaded = meshes.load_link_meshes(ASSETS / name)
    assert set(loaded) == set(bodies)
    for mesh in loaded.values():
        assert len(mesh.faces) > 0
        assert mesh.visual.kind == "vertex" and mesh.visual.vertex_colors.shape == (len(mesh.vertices), 4)


def test_assets_regenerate_byte_for_byte(regenerated):
    for name in ("slave_geometry.json", meshes.SLAVE_GLB, meshes.MASTER_GLB):
        assert (regenerated / name).read_bytes() == (ASSETS / name).read_bytes(), name


def test_committed_meshes_stay_small():
    assert sum((ASSETS / n).stat().st_size for n in (meshes.SLAVE_GLB, meshes.MASTER_GLB)) < 1_000_000


def test_slave_meshes_sit_in_their_frames():
    m = meshes.slave_link_meshes()
    g = slave.default_slave_geometry()
    z_lo, z_hi = m["tool_arm"].bounds[:, 2]
    assert z_lo < 0 and z_hi == pytest.approx(g.tool_arm_length_m, abs=0.005)  # shaft from P to the wrist
    assert m["tool_arm"].bounds[1, 0] - m["tool_arm"].bounds[0, 0] < 0.04
    for jaw in ("jaw_1", "jaw_2"):
        np.testing.assert_allclose(m[jaw].bounds[:, 2], [0.0, g.jaw_length_m], atol=1e-12)
    assert m["jaw_1"].bounds[0, 1] >= 0 >= m["jaw_2"].bounds[1, 1]  # jaw_1 opens towards +y
    # The shaft is 10 mm across (chapter 2).
    z = m["tool_arm"].vertices[:, 2]
    shaft = m["tool_arm"].vertices[np.abs(z - (g.tool_arm_length_m - 0.006)) < 1e-9]  # the shaft's distal rim
    assert len(shaft) > 0
    assert np.max(np.linalg.norm(shaft[:, :2], axis=1)) == pytest.approx(g.tool_diameter_m / 2, rel=1e-6)


def test_master_stylus_mesh_reaches_the_wrist_centre():
    m = meshes.master_link_meshes()
    g = master.DEFAULT_GEOMETRY
    y_lo, y_hi = m["stylus"].bounds[:, 1]
    assert y_lo < -0.05 and g.w_m - 0.02 < y_hi < g.w_m  # handle point at 0, wrist centre at +w


def test_preview_renders_a_png(tmp_path):
    path = tmp_path / "preview.png"
    meshes.render_preview(path, dpi=30)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

"""Paper-style renders, for real (no mocks): a small map with known inverted tets is drawn by each backend;
the PNG has the promised size, is not blank, shows the inverted colour where an inverted tet's cut face
projects, shows the field's colour where a healthy tet's cut face projects, and its colour range is the field's."""

import io

import numpy as np
import pytest
from PIL import Image

import voldist_jax as vj
from voldist_jax._errors import VoldistError
from voldist_jax.core import signed_volumes
from voldist_jax.internal import render as _render

INVERTED_RGB, egl_available, render_paths = _render.INVERTED_RGB, _render.egl_available, _render.render_paths
tet_colours, tet_values, render_map = _render.tet_colours, _render.tet_values, _render.render_map


@pytest.fixture(scope="module")
def bad_map():
    """The cube [-1, 1]³ (3³ hexes, 162 tets), identity map but interior vertex 21 pushed 0.9 along +x."""
    m = vj.cube_mesh(3)
    y = m.points.copy()
    y[21, 0] += 0.9  # (-1/3, -1/3, -1/3) → past its neighbour at x = 1/3
    inv = np.flatnonzero(signed_volumes(y, m.tets) <= 0)
    assert 0 < inv.size < 20
    return m, y, inv, vj.measure(m, y)


def _cut_centers(points, tets, axis, offset):
    """Center of each tet's planar section x_axis = offset (NaN where the plane misses the tet or only
    touches it in an edge or a vertex)."""
    d = points[tets][..., axis] - offset  # (m, 4)
    out = np.full((len(tets), 3), np.nan)
    for t in range(len(tets)):
        p = points[tets[t]]
        pts = [
            p[i] + d[t, i] / (d[t, i] - d[t, j]) * (p[j] - p[i])
            for i in range(4)
            for j in range(4)
            if d[t, i] < 0 <= d[t, j]
        ]
        if len(pts) >= 3 and np.linalg.svd(np.array(pts) - np.mean(pts, axis=0), compute_uv=False)[1] > 1e-6:
            out[t] = np.mean(pts, axis=0)
    return out


def _png(res, figure):
    img = np.asarray(Image.open(io.BytesIO(res.png[figure])).convert("RGB"))
    assert (img.shape[1], img.shape[0]) == res.size[figure]
    return img


def _check(res, m, y, inv, meas):
    k = tet_values(meas.fields, "K")
    ok = ~meas.fields["inverted_t"]
    assert set(np.flatnonzero(meas.fields["inverted_t"])) == set(inv)
    assert (res.vmin, res.vmax) == (k[ok].min(), k[ok].max())  # the colour range follows the field
    img = _png(res, "section")
    assert img.shape[0] > 300 and img.shape[1] > 600
    white = (img > 250).all(-1)
    assert 0.15 < 1 - white.mean() < 0.95, "the picture is blank (or all ink)"
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50
    cen = _cut_centers(m.points, m.tets, res.axis, res.offset)
    cut = np.isfinite(cen[:, 0])
    assert cut[inv].any(), "the default plane passes through the inverted tets"
    magenta = np.array(INVERTED_RGB) * 255
    for t in inv[cut[inv]]:
        x, yy = res.pixel("section", "source_section", cen[t])[0].astype(int)
        assert np.abs(img[yy, x].astype(float) - magenta).max() < 30, (t, img[yy, x])
    want = tet_colours(k, ~ok, res.vmin, res.vmax) * 255
    healthy = np.flatnonzero(cut & ok)
    hits = 0
    for t in healthy:
        x, yy = res.pixel("section", "source_section", cen[t])[0].astype(int)
        hits += np.abs(img[yy, x].astype(float) - want[t]).max() < 12
    assert hits >= 0.8 * healthy.size, f"{hits} of {healthy.size} cut tets show their K colour"
    over = _png(res, "overview")  # the image's boundary: the inverted tets' ring colour is there
    assert (np.abs(over.astype(float) - magenta).max(-1) < 30).sum() > 20


def test_matplotlib_backend_draws_the_inverted_tets_where_they_are(bad_map, tmp_path):
    m, y, inv, meas = bad_map
    res = render_map(m, y, out_dir=tmp_path, prefix="bad_", backend="matplotlib", measurement=meas, size=240)
    assert res.backend == "matplotlib" and "matplotlib" in res.caption
    assert set(res.paths) == set(render_paths(tmp_path, "bad_", ("K",)))
    for p in res.paths.values():
        assert p.exists() and p.name.startswith("bad_") and p.read_bytes()[:4] == b"\x89PNG"
    assert f"inverted {inv.size}" in res.caption and "K̄" in res.caption
    _check(res, m, y, inv, meas)


def test_egl_backend_draws_the_inverted_tets_where_they_are(bad_map, monkeypatch):
    pytest.importorskip("polyscope", reason="the [view] extra (polyscope) is not installed")
    if not egl_available():
        pytest.skip("polyscope is installed but no headless EGL driver opened (apt-get install libegl-mesa0)")
    m, y, inv, meas = bad_map
    monkeypatch.setenv("VOLDIST_RENDER_BACKEND", "auto")
    lines = []
    res = render_map(m, y, measurement=meas, size=240, log=lines.append)
    assert res.backend == "egl" and "EGL" in lines[0]
    _check(res, m, y, inv, meas)
    again = render_map(m, y, measurement=meas, size=240)
    assert again.png["section"] == res.png["section"]  # the camera is fixed: the same picture


def test_the_colour_range_follows_the_chosen_field(bad_map):
    m, y, _, meas = bad_map
    res = render_map(m, y, field="det", axis=2, offset=0.1, backend="matplotlib", measurement=meas, size=128)
    det = meas.fields["det_t"][~meas.fields["inverted_t"]]
    assert (res.vmin, res.vmax) == (det.min(), det.max()) and (res.axis, res.offset) == (2, 0.1)


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"field": "Q"}, "unknown field 'Q'"),
        ({"axis": 3}, "axis must be 0, 1 or 2"),
        ({"axis": 0, "offset": 5.0}, r"plane x = 5 misses the mesh \(x in \[-1, 1\]\)"),
        ({"backend": "vulkan"}, "backend must be one of auto, egl, matplotlib, got 'vulkan'"),
    ],
)
def test_bad_arguments_say_what_was_received(bad_map, kw, match):
    m, y, _, meas = bad_map
    with pytest.raises(VoldistError, match=match):
        render_map(m, y, measurement=meas, **{"backend": "matplotlib", **kw})


def _write_map(folder, m, y, meas=None):
    from voldist_jax.app import write_fields_vtu
    from voldist_jax.geometry import write_mesh

    folder.mkdir(exist_ok=True)
    write_mesh(folder / "src.vtu", m.points, m.tets)
    write_mesh(folder / "img.vtu", y, m.tets)
    write_fields_vtu(folder / "after.vtu", m, y, meas or vj.measure(m, y))


def test_cli_render_pair_and_folder(bad_map, tmp_path, capsys):
    from voldist_jax.app.cli import main

    m, y, _, meas = bad_map
    _write_map(tmp_path / "in", m, y, meas)
    out = tmp_path / "png"
    common = ["--out", str(out), "--backend", "matplotlib", "--size", "96"]
    assert main(["render", str(tmp_path / "in" / "src.vtu"), str(tmp_path / "in" / "img.vtu"), *common]) == 0
    assert sorted(p.name for p in out.iterdir()) == [f"img_{f}_K.png" for f in ("boundary", "overview", "section")]
    said = capsys.readouterr().out
    assert "with matplotlib" in said and "wrote" in said
    # a run folder: after.vtu carries its source positions; img.vtu has the tets of SOURCE
    rc = main(["render", str(tmp_path / "in" / "src.vtu"), str(tmp_path / "in"), *common, "--field", "C"])
    assert rc == 0
    assert {"after_section_C.png", "img_section_C.png", "src_section_C.png"} <= {p.name for p in out.iterdir()}


def test_cli_render_and_view_errors_are_one_line(tmp_path, capsys, monkeypatch):
    from voldist_jax.app.cli import main

    assert main(["render", str(tmp_path / "nope.vtu"), "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == f"voldist: error: {tmp_path / 'nope.vtu'}: no such file or folder"
    m = vj.cube_mesh(1)
    _write_map(tmp_path / "in", m, m.points * 2.0)
    monkeypatch.setitem(__import__("sys").modules, "polyscope", None)  # as if the [view] extra were missing
    assert main(["view", str(tmp_path / "in" / "after.vtu")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("voldist: error: voldist view needs polyscope") and "voldist_jax[view]" in err


def test_cli_view_screenshot_draws_the_volume_meshes(bad_map, tmp_path):
    pytest.importorskip("polyscope", reason="the [view] extra (polyscope) is not installed")
    if not egl_available():
        pytest.skip("no headless EGL driver")
    from voldist_jax.app.cli import main

    m, y, _, meas = bad_map
    _write_map(tmp_path / "in", m, y, meas)
    shot = tmp_path / "view.png"
    assert main(["view", str(tmp_path / "in" / "after.vtu"), "--screenshot", str(shot)]) == 0
    img = np.asarray(Image.open(shot).convert("RGB"))
    assert (img < 250).any(-1).mean() > 0.02


def test_optimize_png_writes_before_and_after_figures(tmp_path):
    from voldist_jax.app.cli import main
    from voldist_jax.geometry import write_mesh

    m = vj.cube_mesh(2)
    write_mesh(tmp_path / "cube.vtu", m.points, m.tets)
    png = tmp_path / "png"
    rc = main(["optimize", str(tmp_path / "cube.vtu"), "--out", str(tmp_path / "o.vtu"), "--png", str(png),
               "--max-steps", "2", "--quiet", "--no-split-boundary-tets"])  # fmt: skip
    assert rc in (0, 1)
    names = sorted(p.name for p in png.iterdir())
    assert names == sorted(f"{w}_{f}_K.png" for w in ("before", "after") for f in ("boundary", "section", "overview"))

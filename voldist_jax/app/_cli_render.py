"""``voldist render`` (paper-style PNGs of a map, headless) and ``voldist view`` (polyscope, interactive).

What to draw: ``SOURCE IMAGE`` (two meshes with the same tets); ``SOURCE`` alone (a ``.vtu`` written by
``measure --vtu``/``run`` carries its source positions; ``X.vtu`` beside ``X.source.vtu`` from
``parametrize`` is that pair; any other mesh is drawn under the identity map); or a folder (a ``run`` or
``parametrize`` output folder, as SOURCE or as IMAGE of SOURCE): every map in it.
"""

from __future__ import annotations

from pathlib import Path

MESH_EXTS = (".vtu", ".vtk", ".msh", ".mesh", ".t")
AXES = {"x": 0, "y": 1, "z": 2}


def _source_sibling(p: Path) -> Path | None:
    s = p.with_name(p.stem + ".source" + p.suffix)
    return s if s.exists() and s != p else None


def _is_source_file(p: Path) -> bool:
    return p.stem.endswith(".source")


def _map_of(path: Path, source: Path | None, notes: list):
    """(mesh, image points, input files) for one image file, or None (with a note) when it is not a map."""
    import numpy as np

    from ..core import TetMesh
    from ..geometry import read_pair, read_raw

    raw = read_raw(path)
    if raw.tets is not None and "source_position" in raw.point_data:
        mesh = TetMesh(np.asarray(raw.point_data["source_position"], dtype=float), raw.tets, name=path.stem)
        return mesh, mesh.image(raw.points, name=path.name), [path]
    if source is not None:
        rs = read_raw(source)
        if rs.tets is not None and raw.tets is not None and np.array_equal(rs.tets, raw.tets):
            mesh, y = read_pair(source, path)
            return mesh, y, [source, path]
    sib = _source_sibling(path)
    if sib is not None:
        mesh, y = read_pair(sib, path)
        return mesh, y, [sib, path]
    notes.append(f"{path}: no source for it (no source_position field, other tets than SOURCE, no .source file)")
    return None


def resolve_maps(source, image=None, notes: list | None = None) -> list:
    """The maps the positional arguments name: a list of (name, mesh, image points, input files)."""
    import numpy as np

    from .._errors import VoldistError
    from ..core import TetMesh
    from ..geometry import read_pair, read_raw

    notes = [] if notes is None else notes
    src = Path(source)
    if not src.exists():
        raise VoldistError(f"{src}: no such file or folder")
    if image is None and src.is_dir():
        folder, src_file = src, None
    elif image is not None and Path(image).is_dir():
        folder, src_file = Path(image), src
    else:
        folder = None
    if folder is not None:
        found = []
        for p in sorted(folder.iterdir()):
            if p.suffix.lower() in MESH_EXTS and not _is_source_file(p) and p.is_file():
                m = _map_of(p, src_file, notes)
                if m is not None:
                    found.append((p.stem, *m))
        if not found:
            raise VoldistError(f"{folder}: no map found in it ({len(notes)} mesh files without a source)")
        return found
    if image is not None:
        mesh, y = read_pair(src, image)
        return [(Path(image).stem, mesh, y, [src, Path(image)])]
    m = _map_of(src, None, [])
    if m is not None:
        return [(src.stem, *m)]
    raw = read_raw(src)
    if raw.tets is None:
        raise VoldistError(f"{src}: holds only image points; give its _s.mat as SOURCE")
    notes.append(f"{src}: no image given: drawing the mesh under the identity map (K = 1)")
    mesh = TetMesh(raw.points, raw.tets, name=src.name)
    return [(src.stem, mesh, np.array(mesh.points), [src])]


def plan_pngs(outs, out_dir, prefix: str, fields) -> dict:
    """Check every PNG path of one map before any work (never an input; folder writable)."""
    from ._render import render_paths

    return {
        k: outs.plan(p, "rendered figure", exts=(".png",)) for k, p in render_paths(out_dir, prefix, fields).items()
    }


def stage_render(outs, planned: dict, mesh, y, fields, measurement=None, log=None, **kw) -> list:
    """Render each field of one map and stage its PNGs (written at ``outs.commit()``); returns the results."""
    from ..core import measure
    from ._render import render_map

    measurement = measurement or measure(mesh, y)
    results = []
    for i, field in enumerate(fields):
        res = render_map(mesh, y, field=field, measurement=measurement, log=log if i == 0 else None, **kw)
        for fig, data in res.png.items():
            outs.stage(planned[f"{fig}_{field}"], lambda tmp, data=data: Path(tmp).write_bytes(data))
        results.append(res)
    return results


def _render_kw(args) -> dict:
    return {
        "axis": AXES[args.axis] if args.axis else None,
        "offset": args.offset,
        "backend": args.backend,
        "size": args.size,
    }


def _cmd_render(args) -> int:
    from rich.console import Console

    from ._paths import OutputSet

    con = Console()
    notes: list = []
    maps = resolve_maps(args.source, args.image, notes)
    fields = list(dict.fromkeys(args.field or ["K"]))
    outs = OutputSet(inputs=[f for m in maps for f in m[3]])
    one = len(maps) == 1 and args.prefix is not None
    prefixes = {name: args.prefix if one else f"{name}_" for name, *_ in maps}
    planned = {name: plan_pngs(outs, args.out, prefixes[name], fields) for name, *_ in maps}
    for n in notes:
        con.print(f"[yellow]note:[/yellow] {n}")
    for name, mesh, y, _ in maps:
        stage_render(outs, planned[name], mesh, y, fields, log=con.print, title=args.title, **_render_kw(args))
    written = outs.commit()
    for p in written:
        con.print(f"wrote {p}")
    return 0


def _cmd_view(args) -> int:
    from rich.console import Console

    from ._render import view_map

    con = Console()
    notes: list = []
    maps = resolve_maps(args.source, args.image, notes)
    for n in notes:
        con.print(f"[yellow]note:[/yellow] {n}")
    if len(maps) > 1:
        con.print(f"[yellow]note:[/yellow] {len(maps)} maps found; showing the first, {maps[0][0]}")
    name, mesh, y, inputs = maps[0]
    if args.screenshot:
        from ._paths import refuse_overwrite

        refuse_overwrite(args.screenshot, *inputs, what="--screenshot")
    view_map(mesh, y, field=args.field, screenshot=args.screenshot)
    if args.screenshot:
        con.print(f"wrote {args.screenshot}")
    return 0


def register(sub):
    from ._render import BACKENDS, FIELDS

    p = sub.add_parser("render", help="paper-style PNGs of a map: boundary and cross sections coloured by K (headless)")
    p.add_argument("source", help="source tet mesh, a .vtu with source positions, or a run/parametrize output folder")
    p.add_argument("image", nargs="?", help="image mesh (same tets as SOURCE), or a folder of images of SOURCE")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the PNGs ({figure}_{field}.png)")
    p.add_argument(
        "--field",
        action="append",
        choices=list(FIELDS),
        help="colour by this per-tet field (repeatable; default K): K (Eq. 8), C (Eq. 9), H (Eq. 7), σ1, σ3, det",
    )
    p.add_argument(
        "--axis", choices=list(AXES), help="section plane normal (default: where the worst tets spread least)"
    )
    p.add_argument("--offset", type=float, help="section plane position on AXIS (default: the worst tets' center)")
    p.add_argument(
        "--backend",
        choices=list(BACKENDS),
        default=None,
        help="auto (EGL if it opens, else matplotlib; also $VOLDIST_RENDER_BACKEND), egl, or matplotlib",
    )
    p.add_argument("--size", type=int, default=420, help="pixels per panel side (default 420)")
    p.add_argument("--prefix", help="file name prefix (one map; default: none; several maps: each map's name_)")
    p.add_argument("--title", help="figure title (default: the mesh name and the field)")
    p.set_defaults(func=_cmd_render)
    v = sub.add_parser("view", help="open the map in polyscope (the [view] extra): fields, slice plane, inverted tets")
    v.add_argument("source", help="as for render")
    v.add_argument("image", nargs="?", help="as for render")
    v.add_argument("--field", choices=list(FIELDS), default="K", help="the quantity shown first (default K)")
    v.add_argument("--screenshot", metavar="PNG", help="draw headless (EGL) into PNG instead of opening a window")
    v.set_defaults(func=_cmd_view)


def plan_before_after(outs, folder, fields=("K",)) -> dict:
    """Plan the ``before_*`` and ``after_*`` PNGs of ``--png DIR`` (checked before any work)."""
    return {when: plan_pngs(outs, folder, f"{when}_", fields) for when in ("before", "after")}


def stage_before_after(outs, planned: dict, mesh, start, result, log=None, what: str = "optimized", fields=("K",)):
    """Render the start map and the result on the same section plane (the start map's default: through its
    worst tets) and stage both figure sets; returns the two :class:`RenderResult` lists."""
    from ..core import measure
    from ._render import tet_values, worst_plane

    before = measure(mesh, start)
    inv = before.fields["inverted_t"]
    axis, center = worst_plane(mesh, tet_values(before.fields, fields[0]), inv, fields[0])
    kw = {"axis": axis, "offset": float(center[axis])}
    name = mesh.name
    r0 = stage_render(outs, planned["before"], mesh, start, fields, before, log, title=f"{name}: start map", **kw)
    r1 = stage_render(outs, planned["after"], mesh, result, fields, None, log, title=f"{name}: {what} map", **kw)
    return r0, r1

"""CLI verbs for domains and maps: ``voldist mesh cube|wave|surface`` and ``voldist map KIND``.

:func:`register` adds both to the main CLI's subparsers; each leaf sets ``func(args) -> int``.
Bad input raises :class:`VoldistError` (the main CLI prints it as one line).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .._errors import MeshFormatError, VoldistError
from ._config import MESHERS
from ._paths import OutputSet

MAX_TETS = 5_000_000  # mesh cube refuses more without --force
BYTES_PER_TET = 400  # measured order of magnitude of a TetMesh with its adjacency, and the writer's copy

MAP_KINDS = ("ball", "cylinder", "cube-ball", "cube-cylinder", "affine", "mobius")


# ---------------------------------------------------------------------------- helpers
def _numbers(text: str, n: int, what: str) -> np.ndarray:
    try:
        vals = [float(v) for v in str(text).replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise VoldistError(f"{what}: expected {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n or not np.isfinite(vals).all():
        raise VoldistError(f"{what}: expected {n} finite comma-separated numbers, got {text!r}")
    return np.asarray(vals)


def _parse_center(text: str):
    return text if text in ("origin", "bbox", "centroid") else _numbers(text, 3, "--center")


def _plan(out, *inputs) -> OutputSet:
    """Check ``--out`` (and that it is no input) before any work."""
    from ..geometry import WRITE_EXTS

    outs = OutputSet(inputs=inputs)
    outs.plan(out, "--out", exts=WRITE_EXTS)
    return outs


def _write(outs: OutputSet, out, mesh_points, tets) -> None:
    from ..geometry import write_mesh

    outs.stage(out, lambda tmp: write_mesh(tmp, mesh_points, tets))
    outs.commit()


def _say_mesh(mesh, out) -> None:
    print(
        f"wrote {out}: {mesh.n_vertices} vertices, {mesh.n_tets} tets, "
        f"{len(mesh.boundary_vertices)} boundary vertices, volume {float(mesh.volumes.sum()):.6g}"
    )


# ---------------------------------------------------------------------------- mesh verbs
def _cmd_mesh_cube(args) -> int:
    from ..geometry import cube_mesh

    if args.n < 1:
        raise VoldistError(f"mesh cube: --n must be >= 1, got {args.n}")
    outs = _plan(args.out)
    n_tets = args.split * args.n**3
    gib = n_tets * BYTES_PER_TET / 2**30
    print(f"mesh cube: N={args.n} gives {n_tets:,} tets, {(args.n + 1) ** 3:,} vertices, about {gib:.2g} GiB")
    if n_tets > MAX_TETS and not args.force:
        raise VoldistError(
            f"mesh cube: {n_tets:,} tets (about {gib:.2g} GiB) is over the limit of {MAX_TETS:,}; "
            "give --force to build it anyway"
        )
    m = cube_mesh(args.n, split=args.split)
    _write(outs, args.out, m.points, m.tets)
    _say_mesh(m, args.out)
    return 0


def _cmd_mesh_wave(args) -> int:
    from ..geometry import wave_mesh

    amps, freqs = args.amplitude or [], args.frequency or []
    if len(amps) != len(freqs) or not amps:
        raise VoldistError(
            f"mesh wave: give --amplitude and --frequency in pairs (one each per wave), got "
            f"{len(amps)} amplitudes {amps} and {len(freqs)} frequencies {freqs}"
        )
    outs = _plan(args.out)
    m = wave_mesh(
        list(zip(amps, freqs)),
        edge_length=args.edge_length,
        resolution=args.resolution,
        r0=args.r0,
        pole_cap=np.radians(args.pole_cap),
        cache=not args.no_cache,
    )
    _write(outs, args.out, m.points, m.tets)
    _say_mesh(m, args.out)
    return 0


def _cmd_mesh_surface(args) -> int:
    from ..geometry import mesh_from_surface_file, mesh_surface_keeping_topology

    outs = _plan(args.out, args.input)
    if args.target_tets is not None and args.target_tets < 1:
        raise VoldistError(f"mesh surface: --target-tets must be >= 1, got {args.target_tets}")
    if (args.target_tets is not None or args.mesher != "auto") and not args.keep_topology:
        raise VoldistError("mesh surface: --target-tets and --mesher cannot be used with --no-keep-topology")
    if args.keep_topology:
        m, rep, trep = mesh_surface_keeping_topology(
            args.input,
            edge_length=args.edge_length,
            repair=args.repair,
            target_tets=args.target_tets,
            meshers=MESHERS[args.mesher],
        )
        if rep is not None:
            print(rep)
        print(trep)
    else:
        m = mesh_from_surface_file(args.input, edge_length=args.edge_length, cache=not args.no_cache)
    _write(outs, args.out, m.points, m.tets)
    _say_mesh(m, args.out)
    return 0


# ---------------------------------------------------------------------------- map verb
def _map_points(args, mesh):
    """Image points and (for radial maps) the report, for ``args.kind``."""
    from .. import geometry

    kind = args.kind
    if kind == "ball":
        return geometry.ball_map(
            mesh, a=args.a, center=_parse_center(args.center), radius=args.radius, return_report=True
        )
    if kind == "cylinder":
        return geometry.cylinder_map(
            mesh, a=args.a, axis=args.axis, center=_parse_center(args.center), radius=args.radius, return_report=True
        )
    if kind == "cube-ball":
        return geometry.cube_ball_map(mesh.points), None
    if kind == "cube-cylinder":
        return geometry.cube_cylinder_map(mesh.points), None
    if kind == "affine":
        if args.matrix is None:
            raise VoldistError('map affine needs --matrix "a,b,c,d,e,f,g,h,i" (row-major 3×3)')
        return geometry.affine_map(
            mesh.points, _numbers(args.matrix, 9, "--matrix"), _numbers(args.offset, 3, "--offset")
        ), None
    if kind == "mobius":
        pole = None if args.pole is None else _numbers(args.pole, 3, "--pole")
        return geometry.mobius_map(mesh.points, pole=pole, radius=args.inversion_radius), None
    raise VoldistError(f"unknown map kind {kind!r}; choose from {', '.join(MAP_KINDS)}")


def _cmd_map(args) -> int:
    from ..core import TetMesh, signed_volumes
    from ..geometry import read_raw

    outs = _plan(args.out, args.source)
    raw = read_raw(args.source)
    if raw.tets is None:
        raise MeshFormatError(f"{args.source}: holds only image points; give a mesh with tets as SOURCE")
    mesh = TetMesh(raw.points, raw.tets, name=Path(args.source).name)
    y, report = _map_points(args, mesh)
    y = mesh.image(y, name=f"map {args.kind}")
    # Same tets as written in SOURCE (before any re-orientation), so `voldist measure SOURCE OUT` pairs them.
    _write(outs, args.out, y, raw.tets)
    if report is not None:
        print(report)
    else:
        n_inv = int((signed_volumes(y, mesh.tets) <= 0).sum())
        print(f"{args.kind} map: inverted tets: {n_inv} of {mesh.n_tets}")
    print(f"wrote {args.out}: {mesh.n_vertices} image points, the {mesh.n_tets} tets of {args.source}")
    return 0


# ---------------------------------------------------------------------------- registration
def _add_mesh(sub) -> None:
    p = sub.add_parser("mesh", help="make a tet mesh: cube, wave domain (Eq. 25/29), or a closed surface")
    verbs = p.add_subparsers(dest="mesh_kind", metavar="{cube,wave,surface}")
    verbs.required = True

    c = verbs.add_parser("cube", help="the cube [-1,1]^3 as N^3 hexes split into tets (Fig. 1)")
    c.add_argument("--n", type=int, required=True, help="hexes per side")
    c.add_argument("--split", type=int, choices=(5, 6), default=6, help="tets per hex (default 6)")
    c.add_argument("--out", required=True, help="output mesh file (.vtu .msh .t ...)")
    c.add_argument("--force", action="store_true", help=f"build meshes over {MAX_TETS:,} tets")
    c.set_defaults(func=_cmd_mesh_cube)

    w = verbs.add_parser("wave", help="the volume inside r = r0 + Σ A cos(ωφ) cos(ωθ) (Eq. 25, 29), by pytetwild")
    w.add_argument("--amplitude", type=float, action="append", help="A (repeat with --frequency for compositions)")
    w.add_argument("--frequency", type=float, action="append", help="ω, an integer (repeat for compositions)")
    w.add_argument("--edge-length", type=float, default=0.05, help="target edge length / bbox diagonal (default 0.05)")
    w.add_argument("--resolution", type=int, default=5, help="icosphere subdivisions of the surface (default 5)")
    w.add_argument("--r0", type=float, default=1.0, help="base radius (default 1)")
    w.add_argument(
        "--pole-cap",
        type=float,
        default=18.0,
        help="polar cap half-angle in degrees where the wave tapers to 0 (default 18)",
    )
    w.add_argument("--no-cache", action="store_true", help="do not read or write the tet-mesh cache")
    w.add_argument("--out", required=True)
    w.set_defaults(func=_cmd_mesh_wave)

    s = verbs.add_parser("surface", help="tetrahedralize a closed surface (.obj .off .stl .ply) with pytetwild")
    s.add_argument("input", metavar="IN")
    s.add_argument("--edge-length", type=float, default=0.05, help="target edge length / bbox diagonal (default 0.05)")
    s.add_argument("--no-cache", action="store_true", help="do not read or write the tet-mesh cache")
    s.add_argument(
        "--repair",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="repair the surface first (merge by position, drop degenerate faces, MeshFix); default on",
    )
    s.add_argument(
        "--keep-topology",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="check genus 0 and keep the boundary's topology (pytetwild, else TetGen); default on. "
        "--no-keep-topology: plain pytetwild on the checked surface",
    )
    s.add_argument(
        "--target-tets",
        type=int,
        help="mesh again (rescaled edge length; for TetGen a simplified surface) until the tet count is within "
        "5%% of this; with --keep-topology",
    )
    s.add_argument(
        "--mesher",
        choices=tuple(MESHERS),
        default="auto",
        help="with --keep-topology: auto (pytetwild, else TetGen), pytetwild or tetgen (default auto)",
    )
    s.add_argument("--out", required=True)
    s.set_defaults(func=_cmd_mesh_surface)


def _add_map(sub) -> None:
    p = sub.add_parser(
        "map", help="map a tet mesh: ball (Eq. 24), cylinder (Eq. 23), cube maps (Eq. 22), affine, mobius"
    )
    p.add_argument("kind", choices=MAP_KINDS, metavar="KIND", help=" | ".join(MAP_KINDS))
    p.add_argument("source", metavar="SOURCE", help="source tet mesh")
    p.add_argument("--out", required=True, help="output mesh: the image points with SOURCE's tets")
    p.add_argument("--a", type=float, default=1.0, help="radial exponent a of Eq. 23-24 (default 1)")
    p.add_argument("--center", default="origin", help="origin | bbox | centroid | X,Y,Z (default origin)")
    p.add_argument("--radius", type=float, default=1.0, help="radius of the target ball / cylinder (default 1)")
    p.add_argument("--axis", choices=("x", "y", "z"), default="z", help="cylinder axis (default z)")
    p.add_argument("--matrix", help='affine: "a,b,c,d,e,f,g,h,i" row-major 3x3')
    p.add_argument("--offset", default="0,0,0", help='affine: "x,y,z" translation (default 0,0,0)')
    p.add_argument("--pole", help="mobius: inversion center X,Y,Z (default outside the bounding box along +x)")
    p.add_argument("--inversion-radius", type=float, help="mobius: inversion sphere radius")
    p.set_defaults(func=_cmd_map)


def register(subparsers) -> None:
    """Add the ``mesh`` and ``map`` subcommands to an argparse ``subparsers`` object."""
    _add_mesh(subparsers)
    _add_map(subparsers)


def build_parser() -> argparse.ArgumentParser:
    """A stand-alone parser with just these verbs (for tests and ``python -m``)."""
    parser = argparse.ArgumentParser(prog="voldist")
    sub = parser.add_subparsers(dest="command")
    sub.required = True
    register(sub)
    return parser

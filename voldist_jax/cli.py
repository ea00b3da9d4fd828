"""The ``voldist`` command: a thin argparse layer over the library.

Verbs: ``measure``, ``mesh`` / ``map`` (domains and parametrizations), ``optimize``, ``run``.
All computation is in float64. Bad input ends with one line ``voldist: error: ...`` and exit 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _enable_x64():
    import jax

    jax.config.update("jax_enable_x64", True)


def refuse_overwrite(out, *inputs):
    """Raise if an output path is one of the input paths (nothing the user gave is overwritten)."""
    from ._errors import VoldistError

    if out is None:
        return
    o = Path(out).resolve()
    for i in inputs:
        if i is not None and Path(i).resolve() == o:
            raise VoldistError(f"output {out} is an input file; choose another path")


def _cmd_measure(args) -> int:
    import warnings

    from rich.console import Console

    from ._io import fields_for_vtu, read_pair, write_mesh
    from ._mesh import OrientationNotice
    from ._report import print_summary, write_json
    from ._stats import measure

    refuse_overwrite(args.json, args.source, args.target)
    refuse_overwrite(args.vtu, args.source, args.target)
    console = Console(stderr=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OrientationNotice)
        mesh, y = read_pair(args.source, args.target)
    for w in caught:
        if issubclass(w.category, OrientationNotice):
            console.print(f"[yellow]note:[/yellow] {w.message} (source and image alike)")
    r = measure(mesh, y, weights=args.weights, sigma=args.sigma, directions=args.directions, det_from=args.det_from)
    print_summary(r.summary, title=f"{Path(args.source).name} → {Path(args.target).name}", console=console)
    if args.json:
        write_json(args.json, {**r.summary, "options": r.options, "source": str(args.source), "target": str(args.target)})
        console.print(f"wrote {args.json}")
    if args.vtu:
        pdata, cdata = fields_for_vtu(r.fields)
        write_mesh(args.vtu, y, mesh.tets, pdata, cdata)
        console.print(f"wrote {args.vtu} (image mesh with per-vertex and per-tet fields)")
    return 0


def _add_measure(sub):
    p = sub.add_parser("measure", help="measure the distortion of a map SOURCE → TARGET (same tets)")
    p.add_argument("source", help="source tet mesh (.vtu .vtk .msh .mesh .t, or ABCD _s.mat)")
    p.add_argument("target", help="image mesh with the same tets (or ABCD _t.mat)")
    p.add_argument("--json", metavar="PATH", help="write the summary as JSON")
    p.add_argument("--vtu", metavar="PATH", help="write the image with K, C, H, σ fields for ParaView")
    p.add_argument("--weights", choices=("volume", "uniform"), default="volume", help="Eq. 15 ring weights")
    p.add_argument("--sigma", choices=("exact", "sampled"), default="exact", help="singular values: SVD or Eq. 16")
    p.add_argument("--directions", type=int, default=64, metavar="M", help="sampled directions (--sigma sampled)")
    p.add_argument("--det-from", choices=("jacobian", "volume"), default="jacobian",
                   help="det for sampled σ2: of the vertex Jacobian, or averaged volume ratios (Eq. 17)")  # fmt: skip
    p.set_defaults(func=_cmd_measure)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="voldist", description="Volumetric distortion of maps between tet meshes.")
    from . import __version__

    ap.add_argument("--version", action="version", version=f"voldist_jax {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    _add_measure(sub)
    for modname in ("_cli_domains", "_cli_optimize", "_cli_run"):
        try:
            mod = __import__(f"voldist_jax.{modname}", fromlist=["register"])
        except ModuleNotFoundError as e:
            if e.name != f"voldist_jax.{modname}":
                raise
            continue
        mod.register(sub)
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    _enable_x64()
    from ._errors import VoldistError

    try:
        return int(args.func(args) or 0)
    except (VoldistError, FileNotFoundError) as e:
        print(f"voldist: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("voldist: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""``voldist measure SOURCE TARGET``: the paper's measures of a map, as a table, JSON and VTU fields."""

from __future__ import annotations

from pathlib import Path


def _cmd_measure(args) -> int:
    import warnings

    from rich.console import Console

    from ..core import OrientationNotice, measure
    from ..geometry import WRITE_EXTS, fields_for_vtu, read_pair, write_mesh
    from ._paths import OutputSet
    from ._report import write_json

    outs = OutputSet(inputs=[args.source, args.target])
    if args.json:
        outs.plan(args.json, "--json")
    if args.vtu:
        outs.plan(args.vtu, "--vtu", exts=WRITE_EXTS)
    console = Console(stderr=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OrientationNotice)
        mesh, y = read_pair(args.source, args.target)
    for w in caught:
        if issubclass(w.category, OrientationNotice):
            console.print(f"[yellow]note:[/yellow] {w.message} (source and image alike)")
    r = measure(mesh, y, weights=args.weights, sigma=args.sigma, directions=args.directions, det_from=args.det_from)
    from ._report import print_summary

    print_summary(r.summary, title=f"{Path(args.source).name} → {Path(args.target).name}", console=console)
    if args.json:
        report = {**r.summary, "options": r.options, "source": str(args.source), "target": str(args.target)}
        outs.stage(args.json, lambda tmp: write_json(tmp, report))
    if args.vtu:
        pdata, cdata = fields_for_vtu(r.fields)
        outs.stage(args.vtu, lambda tmp: write_mesh(tmp, y, mesh.tets, pdata, cdata))
    outs.commit()
    if args.json:
        console.print(f"wrote {args.json}")
    if args.vtu:
        console.print(f"wrote {args.vtu} (image mesh with per-vertex and per-tet fields)")
    return 0


def register(sub):
    p = sub.add_parser("measure", help="measure the distortion of a map SOURCE → TARGET (same tets)")
    p.add_argument("source", help="source tet mesh (.vtu .vtk .msh .mesh .t, or ABCD _s.mat)")
    p.add_argument("target", help="image mesh with the same tets (or ABCD _t.mat)")
    p.add_argument("--json", metavar="PATH", help="write the summary as JSON")
    p.add_argument("--vtu", metavar="PATH", help="write the image with K, C, H, σ fields for ParaView")
    p.add_argument("--weights", choices=("volume", "uniform"), default="volume", help="Eq. 15 ring weights")
    p.add_argument("--sigma", choices=("exact", "sampled"), default="exact", help="singular values: SVD or Eq. 16")
    p.add_argument("--directions", type=int, default=64, metavar="M", help="sampled directions (--sigma sampled)")
    p.add_argument(
        "--det-from",
        choices=("jacobian", "volume"),
        default="jacobian",
        help="det for sampled σ2: of the vertex Jacobian, or averaged volume ratios (Eq. 17)",
    )
    p.set_defaults(func=_cmd_measure)

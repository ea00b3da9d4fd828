"""What the ``parametrize`` and ``compare`` verbs do to one input: read or mesh it (:func:`load_volume`), and
parametrize it with its outputs staged and its report made (:func:`parametrize_one`)."""

from __future__ import annotations

import contextlib
import dataclasses
import time
from pathlib import Path

from .._errors import VoldistError
from ._cli_render import stage_before_after
from ._progress import StageProgress


def load_volume(source, edge_length: float, log) -> tuple:
    """The source tet mesh (and, for a surface file, how it was made: a dict, else None)."""
    from ..geometry import SURFACE_EXTS, mesh_surface_keeping_topology, read_mesh
    from ._config import resolve_path

    p = resolve_path(str(source))  # data:REL and shipped:NAME too
    if p.suffix.lower() in SURFACE_EXTS:
        with log.spinner(f"meshing {p.name}") if isinstance(log, StageProgress) else contextlib.nullcontext():
            mesh, rep, trep = mesh_surface_keeping_topology(p, edge_length=edge_length)
        log(str(rep))
        log(str(trep))
        made = {"repair": dataclasses.asdict(rep) if rep else None, "tetrahedralization": dataclasses.asdict(trep)}
        return mesh, made
    return read_mesh(p), None


def parametrize_one(source, out: Path, outs, popt, oopt, log, edge_length: float, pngs=None, console=None) -> dict:
    """Mesh (if a surface) and parametrize ``source``; stage ``out`` (and ``OUT.source.vtu`` when the mesh was
    made or refined) into ``outs``; return the JSON report (``parametrize --json``'s, ``meshing`` a stage)."""
    from ..geometry import write_mesh
    from ..parametrization import parametrize
    from ._report import print_summary

    t0 = time.perf_counter()
    mesh, made = load_volume(source, edge_length, log)
    t_mesh = time.perf_counter() - t0
    res = parametrize(mesh, popt, oopt, progress=log)
    if console is not None:
        print_summary(res.summary_start, title=f"start map ({popt.start})", console=console)
        print_summary(res.summary, title="parametrization", console=console)
    wrote_source = made is not None or res.mesh is not mesh
    src_out = out.with_name(out.stem + ".source" + out.suffix)
    if pngs:  # the start map and the parametrization, on the same section plane
        stage_before_after(outs, pngs, res.mesh, res.start_points, res.points, log, "parametrization")
    if wrote_source:  # a mesh we made or refined: write the source the map is defined on
        outs.stage(src_out, lambda tmp: write_mesh(tmp, res.mesh.points, res.mesh.tets))
    outs.stage(out, lambda tmp: write_mesh(tmp, res.points, res.mesh.tets))
    report = res.as_dict() | {
        "source": str(source),
        "source_mesh": made,
        "options": popt.as_dict(),
        "source_out": str(src_out) if wrote_source else None,
    }
    stages = {"meshing": {"seconds": t_mesh}} if made is not None else {}
    report["stages"] = stages | report["stages"]
    report["seconds"] = report["seconds"] + (t_mesh if made is not None else 0.0)
    return report


def shape_names(paths, what: str) -> list[str]:
    """The file stems of the shapes, which name their outputs (they must be distinct; ``what`` names the verb).

    >>> shape_names(["a/cat.obj", "b/dog.obj"], "compare --out-dir")
    ['cat', 'dog']
    """
    names = [Path(p).stem for p in paths]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise VoldistError(f"{what}: shapes must have distinct file names, got {dup} more than once")
    return names

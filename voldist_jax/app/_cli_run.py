"""``voldist run CONFIG.yaml [--set key=value ...] [--out DIR]`` and ``voldist check-config``."""

from __future__ import annotations


def _cmd_run(args) -> int:
    from ._runner import parse_shard, run_experiment

    run_experiment(args.config, args.set or (), out=args.out, progress=not args.quiet, shard=parse_shard(args.shard))
    return 0


def _cmd_check(args) -> int:
    from ._runner import check_data_files, load_config

    for c in args.configs:
        cfg, mod = load_config(c, args.set or ())
        n_data = len(check_data_files(cfg, mod))
        print(
            f"{c}: ok ({cfg.experiment}, {len(cfg.sweep) and 'sweep over ' + ', '.join(cfg.sweep) or 'single point'}"
            + (f", {n_data} data files found)" if n_data else ")")
        )
    return 0


def register(sub):
    p = sub.add_parser("run", help="run an experiment from a config (configs/*.yaml)")
    p.add_argument(
        "config",
        help="a config file, or the name of a shipped one (default, fig1, fig2, fig5, fig6, fig6_pairs, optimize)",
    )
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a config value (dotted key)")
    p.add_argument("--out", default="runs", help="output root (default: runs/)")
    p.add_argument(
        "--shard",
        metavar="I/N",
        help="run only every N-th sweep point from the I-th into the point cache (job arrays); a plain run then merges",
    )
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_run)
    c = sub.add_parser("check-config", help="validate configs without running them")
    c.add_argument("configs", nargs="+", help="config files or shipped config names")
    c.add_argument("--set", action="append", metavar="KEY=VALUE")
    c.set_defaults(func=_cmd_check)

"""``imurig demo``: the seed paper's experiment, synthesised and checked."""

from __future__ import annotations


def register(sub) -> None:
    d = sub.add_parser("demo", help="the seed paper's experiment, synthesised and checked",
                       epilog="example: imurig demo -o imurig-demo")
    d.add_argument("-o", "--output", default="imurig-demo", help="output folder")
    d.set_defaults(func=run)


def run(args) -> int:
    from ..demo import run as run_demo
    from .outputs import check_output

    check_output(args.output, [], None, folder=True)
    res = run_demo(args.output)
    return 0 if res["max_error_deg"] < 1e-6 else 1

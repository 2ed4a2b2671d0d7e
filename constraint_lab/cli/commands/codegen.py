"""``constraint-lab codegen NAME``: the exact C and gradient of a constraint as source.

Prints (or writes atomically with ``--out``) the C99 function, numpy module or Warp module of one
constraint in one dimension; see ``docs/codegen.md`` for the layout.
"""

from __future__ import annotations

from ...codegen import LANGUAGES, generate
from ...errors import ConstraintError, NotTraceable
from ..exitcodes import CLIError, ExitCode

HELP = "print the exact C and gradient of a constraint as C99, numpy or Warp source"


def add_arguments(parser) -> None:
    parser.add_argument("name", metavar="NAME", help="the constraint (a glob must match one)")
    parser.add_argument(
        "--lang",
        choices=list(LANGUAGES),
        default="c",
        help="c: a C99 function; python: a numpy module; warp: NVIDIA Warp @wp.funcs "
        "and a numpy-in/out function (default: c)",
    )
    parser.add_argument(
        "--dim", type=int, metavar="D", help="point dimension (default: the constraint's last declared dim)"
    )
    parser.add_argument("--out", metavar="FILE|-", help="write here (atomically) instead of stdout ('-': stdout)")
    parser.add_argument(
        "--function",
        metavar="IDENT",
        help="name of the generated function (default: the constraint's name made a valid identifier)",
    )


def run(args, ctx) -> int:
    ctx.check_outputs({"--out": args.out})
    chosen = ctx.select([args.name])
    if len(chosen) > 1:
        raise CLIError(
            ExitCode.USAGE,
            f"'{args.name}' matches {len(chosen)} constraints ({', '.join(c.name for c in chosen)}); codegen takes one",
        )
    c = chosen[0]
    try:
        source = generate(c, args.lang, args.dim, function=args.function, registry=ctx.registry())
    except (NotTraceable, ConstraintError, ValueError) as exc:
        raise CLIError(ExitCode.USAGE, " ".join(str(exc).split())) from None
    if args.out is not None:
        ctx.write_file(args.out, source)
    else:
        ctx.stdout.write(source)
    return ExitCode.OK

"""``ose-marl maps``: list, print and generate maps. The parser reads the generators' options
from their light half (:mod:`ose_marl.envs.generator_options`); the maps load when it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from ose_marl.atomic import write_atomic_text
from ose_marl.cli.options import PROG, bounded_int
from ose_marl.envs.generator_options import KINDS

DEFAULT_SIZE, DEFAULT_ROBOTS = (20, 20), 3


def _option_kinds() -> dict[str, list[str]]:
    kinds: dict[str, list[str]] = {}
    for kind, kind_options in KINDS.items():
        for option in kind_options.options:
            kinds.setdefault(option.name, []).append(kind)
    return kinds


#: Every option of every generator kind: name -> the kinds that take it (the registry's order).
GENERATOR_OPTION_KINDS = _option_kinds()
#: The flags of 'maps generate' (flag, argparse dest), refused for any other map: the generic
#: ones and one per generator option (--openings, --room, --density, ...).
GENERATOR_FLAGS = (
    *(("--size", "size"), ("--robots", "robots"), ("--seed", "seed")),
    *(("--out", "out"), ("--force", "force")),
    *((f"--{name}", f"option_{name}") for name in GENERATOR_OPTION_KINDS),
)


def command_maps(args: argparse.Namespace) -> int:
    from ose_marl.envs.maps import MAPS, load_map
    from ose_marl.evaluation.reports import text_table

    if args.name == "generate":
        return _generate_map(args)
    if args.kind is not None:
        raise ValueError(f"maps takes one NAME, got {args.name!r} and {args.kind!r}")
    # "is", not "in (None, False)": --seed 0 or --openings 0 equals False and is given all the same.
    given = [
        flag
        for flag, dest in GENERATOR_FLAGS
        if getattr(args, dest) is not None and getattr(args, dest) is not False
    ]
    if given:
        raise ValueError(
            f"{', '.join(given)} only apply to 'maps generate KIND'; 'maps {args.name or ''}' "
            "prints a map as it is (drop them, or generate a map: maps generate KIND --size HxW "
            "--robots N --seed S)"
        )
    if args.name is not None:
        print(load_map(args.name).to_text(), end="")
        return 0
    rows = []
    for name in MAPS:
        world = load_map(name)
        rows.append([name, f"{world.height} x {world.width}", str(world.n_robots)])
    print(text_table(["map", "size", "robots"], rows))
    print(f"\nprint one with: {PROG} maps NAME (its text is a valid map file)")
    return 0


def _generate_map(args: argparse.Namespace) -> int:
    from ose_marl.envs.maps import generate_map

    if args.kind is None:
        raise ValueError(f"maps generate needs a KIND: one of {', '.join(KINDS)}")
    height, width = args.size or DEFAULT_SIZE
    robots = DEFAULT_ROBOTS if args.robots is None else args.robots
    options = {}
    for name, kinds in GENERATOR_OPTION_KINDS.items():
        value = getattr(args, f"option_{name}")
        if value is None:
            continue
        if args.kind not in kinds:
            takes = (
                f"options: {', '.join('--' + o.name for o in KINDS[args.kind].options)}"
                if args.kind in KINDS and KINDS[args.kind].options
                else "no options"
            )
            raise ValueError(
                f"--{name} applies to {', '.join(kinds)} maps, not to {args.kind!r} ({takes})"
            )
        options[name] = value
    world = generate_map(args.kind, height, width, robots, args.seed or 0, **options)
    if args.out is None:
        print(world.to_text(), end="")
        return 0
    out = Path(args.out)
    if out.exists() and not args.force:
        raise FileExistsError(f"{out} already exists; pass --force to overwrite it")
    write_atomic_text(out, world.to_text())
    print(f"wrote {world.name} ({height} x {width}, {world.n_robots} robots) to {out}")
    return 0


def seed(text: str) -> int:
    """An integer; its bound is the generator's (one bound, one message)."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None


def _option_value(option):
    """The argparse type of a generator option: an integer or a number; its range is the
    generator's (one bound, one message)."""
    wanted_int = isinstance(option.default, int)

    def value(text: str) -> float | int:
        try:
            return int(text) if wanted_int else float(text)
        except ValueError:
            what = "an integer" if wanted_int else "a number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}") from None

    return value


def map_size(text: str) -> tuple[int, int]:
    height, x, width = text.lower().partition("x")
    if not (x and height.isdigit() and width.isdigit()):
        raise argparse.ArgumentTypeError(
            f"must be HEIGHTxWIDTH, two whole numbers such as 21x21, not {text!r}"
        )
    return int(height), int(width)


def add_parser(commands) -> None:
    maps = commands.add_parser(
        "maps",
        help="list the built-in maps, print one, or generate one",
        description="List the built-in maps; with NAME print that map (a built-in, generated "
        "or file map) as text; 'maps generate KIND --size HxW --robots N --seed S [--OPTION "
        "VALUE ...]' prints (or with --out writes) a generated map, the same text as the name "
        "KIND-HxW-rN-sS[-OPTIONVALUE...] gives everywhere a map is accepted.",
    )
    maps.add_argument(
        "name", nargs="?", metavar="NAME", help="a map name or file path, or 'generate'"
    )
    maps.add_argument("kind", nargs="?", metavar="KIND", help=f"with generate: {', '.join(KINDS)}")
    generator = maps.add_argument_group("generate")
    # Defaults of None, resolved in _generate_map: a flag given to a map that is not generated
    # is refused, not ignored.
    generator.add_argument("--size", type=map_size, default=None, help="HxW (default: 20x20)")
    generator.add_argument(
        "--robots", type=bounded_int(1, 1_000_000), default=None, help="robots (default: 3)"
    )
    generator.add_argument(
        "--seed", type=seed, default=None, help="an integer in [0, 2^62] (default: 0)"
    )
    for name, kinds in GENERATOR_OPTION_KINDS.items():
        # The first kind that takes the option gives its type, range and help.
        option = next(o for o in KINDS[kinds[0]].options if o.name == name)
        generator.add_argument(
            f"--{name}",
            dest=f"option_{name}",
            type=_option_value(option),
            default=None,
            metavar="N" if isinstance(option.default, int) else "X",
            help=f"{', '.join(kinds)}: {option.doc}, {option.interval} (default: "
            f"{option.default}; a value other than the default is part of the map's name)",
        )
    generator.add_argument("--out", metavar="FILE", default=None, help="write the map text here")
    generator.add_argument("--force", action="store_true", help="overwrite --out")
    maps.set_defaults(handler=command_maps)

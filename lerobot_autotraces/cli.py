"""The one convention of every `autotraces-*` command and `benchmarks/` script.

A dataclass config parsed by draccus as LeRobot's scripts parse theirs (`--key=value`, nested
`--a.b=value`, `--config_path=FILE`), LeRobot's `init_logging`, and one error format: bad input ends the
command with `autotraces-X: <what is wrong and how to fix it>` on stderr and exit status 2, never a
traceback (an option value of the wrong type, `--episodes=1.5`, is bad input of every command). Anything
else is a bug and keeps its traceback. The video encoder's banners stay off the console.
"""

import functools
import os
import re
import sys
import typing
from collections.abc import Callable
from typing import Any, NoReturn

import draccus
from draccus.utils import DecodingError, ParsingError
from lerobot.utils.utils import init_logging

BAD_INPUT_EXIT_STATUS = 2
# SVT-AV1 (LeRobot's video encoder) prints a dozen `Svt[info]` banner lines per encoded video; 1 keeps its
# errors only. A user's own SVT_LOG wins.
SVT_LOG_LEVEL = "1"


def refuse(command: str, problem: object) -> NoReturn:
    """End `command` for bad input: one line naming the problem (a message of several lines, such as
    draccus' for a misspelled key in a nested section, is joined into one), exit status 2."""
    line = " ".join(str(problem).split())
    print(f"{command}: {line}", file=sys.stderr, flush=True)
    raise SystemExit(BAD_INPUT_EXIT_STATUS)


# How draccus words a bad value of an optional nested config: a bad field (`--closed_loop.episodes=1.5`) or
# a value that is no section at all (`--closed_loop=true`).
OPTIONAL_SECTION_PROBLEM = re.compile(r"Could not decode the value into any of the given types: (\w+): (.*)")
FIELD_PROBLEM = re.compile(r"`(\w+)`: (.*)")


def _decoding_problem(err: DecodingError) -> tuple[str, str]:
    """The option and what is wrong with it; a field of an optional section is named in full."""
    key = ".".join(err.key_path)
    section = OPTIONAL_SECTION_PROBLEM.fullmatch(" ".join(str(err.message).split()))
    if not section:
        return key, err.message
    field = FIELD_PROBLEM.fullmatch(section.group(2))
    if field:
        return f"{key}.{field.group(1)}", field.group(2)
    if "object has no attribute" in section.group(2):  # a plain value where the section's fields belong
        fields = f"--{key}.FIELD=VALUE (or --{key}={{}})"
        return key, f"{section.group(1)} is a section: give its fields, {fields}."
    return key, err.message


def command(name: str, bad_input: tuple[type[BaseException], ...] = ()) -> Callable:
    """Turn `main(cfg: SomeConfig)` into the command `name`: `main(args=None)` parses `args` (default:
    the command line) into SomeConfig and runs it; the `bad_input` exceptions (raised while parsing or
    running) end it through `refuse`. It returns None whatever the body returns: a console script exits
    with `sys.exit(main())`, so any other value would end a successful run with status 1."""

    def decorate(body: Callable[[Any], Any]) -> Callable[[list[str] | None], None]:
        hints = typing.get_type_hints(body)
        config_class = hints[next(iter(k for k in hints if k != "return"))]

        @functools.wraps(body)
        def main(args: list[str] | None = None) -> None:
            os.environ.setdefault("SVT_LOG", SVT_LOG_LEVEL)  # before any encoder starts, workers inherit it
            init_logging()
            try:
                cfg = draccus.parse(config_class, args=args)
                body(cfg)
            except DecodingError as err:  # an option value of the wrong type (`--episodes=1.5`)
                key, message = _decoding_problem(err)
                refuse(name, f"--{key}: {message}" if key else message)
            except ParsingError as err:
                # A nested config's own check (its __post_init__) refused a value: that is bad input too.
                if isinstance(err.__cause__, (ValueError, *bad_input)):
                    refuse(name, err.__cause__)
                raise
            except bad_input as err:
                refuse(name, err)

        return main

    return decorate

"""The command-line reference, generated from the ``milc`` click commands.

``markdown()`` walks the command tree (``milc demo``, ``milc reproduce``, ``milc campaign …``,
``milc export``) and gives, for each command, its ``--help`` text exactly as the command
prints it: every option, its default and its help. The documentation build writes it to
``docs/_generated/cli.md``, which ``docs/cli.md`` includes.
"""

from __future__ import annotations

from collections.abc import Iterator

import click

from milc.cli import main


def commands(
    cmd: click.Command = main, parent: click.Context | None = None, name: str = "milc"
) -> Iterator[tuple[str, click.Context]]:
    """(full name, context) of ``cmd`` and of each of its subcommands, depth first."""
    ctx = click.Context(cmd, info_name=name, parent=parent, terminal_width=92, max_content_width=92)
    yield ctx.command_path, ctx
    if isinstance(cmd, click.Group):
        for sub in cmd.list_commands(ctx):
            child = cmd.get_command(ctx, sub)
            if child is not None and not child.hidden:
                yield from commands(child, ctx, sub)


def markdown() -> str:
    """One section per command: its first help line, then its ``--help`` output."""
    out = []
    for path, ctx in commands():
        level = "#" * min(path.count(" ") + 2, 4)
        out += [f"{level} `{path}`", "", "```text", ctx.get_help().rstrip(), "```", ""]
    return "\n".join(out)

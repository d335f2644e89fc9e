"""The ``markerbench`` subcommands: one module each, every one a built-in plugin.

Each module below implements the ``register_commands`` hook exactly as a third-party
plugin does (``@markerbench.hookimpl``) and is registered with the plugin manager by
:mod:`markerbench.plugins`. The tuple's order is the order of the subcommand list in
``markerbench --help``: finding what is installed, measuring, re-scoring and gating,
the studies built on runs, then the plugin author's check. Commands contributed by
plugins (``train``, ``export``, ...) follow, in the order the plugins load.
"""

COMMAND_MODULES = (
    "markerbench.commands.listing",  # list
    "markerbench.commands.run",  # run
    "markerbench.commands.report",  # report
    "markerbench.commands.compare",  # compare
    "markerbench.commands.reference",  # reference
    "markerbench.commands.tune",  # tune
    "markerbench.commands.sweep",  # sweep
    "markerbench.commands.track",  # track
    "markerbench.commands.check_plugin",  # check-plugin
)

"""The options built from the config dataclasses (cli/options.py): every command's
defaults build the library's default config, and its --help shows the fields' help."""

from __future__ import annotations

import pytest
import typer.main
from maniwav_cli.app import _register, app
from maniwav_cli.options import ConfigOptions

from maniwav_data.config import help_of

COMMANDS = (
    "ingest",
    "export",
    "calibrate-latency",
    "augment",
    "split",
    "detect-tags",
    "check-deploy",
    "report",
    "build-noise-bank",
    "demo",
)


def _config_options() -> list[tuple[str, str, ConfigOptions]]:
    """``(command, parameter, options)`` of every config parameter of the commands."""
    import inspect

    found = []
    for name in COMMANDS:
        _register(name)
        info = next(c for c in app.registered_commands if c.name == name)
        fn = info.callback.__wrapped__  # type: ignore[union-attr]  # the command as written
        found += [
            (name, p.name, p.default)
            for p in inspect.signature(fn).parameters.values()
            if isinstance(p.default, ConfigOptions)
        ]
    return found


CONFIGS = _config_options()


def test_every_command_with_config_options_is_found() -> None:
    assert {name for name, _, _ in CONFIGS} == set(COMMANDS)


@pytest.mark.parametrize(("command", "param", "options"), CONFIGS, ids=lambda v: str(v)[:30])
def test_the_option_defaults_build_the_default_config(
    command: str, param: str, options: ConfigOptions
) -> None:
    values = {p.name: p.default.default for p in options.parameters()}
    if not options.deferred:
        assert options.build(values) == options.cls(), (command, param)
        return
    # augment: its config refuses to do nothing, so a baseline is given as the command would
    from maniwav_data.config.augment import BaselineConfig

    built = options.pop(values)(**{"baselines.mask_below_hz": 500.0})
    assert built == options.cls(baselines=BaselineConfig(mask_below_hz=500.0)), command


@pytest.mark.parametrize("command", COMMANDS)
def test_help_shows_each_fields_help(command: str) -> None:
    _register(command)
    click_command = typer.main.get_command(app).commands[command]  # type: ignore[attr-defined]
    helps = {p.name: p.help or "" for p in click_command.params}
    for name, _param, options in CONFIGS:
        if name != command:
            continue
        for field_name, flag in options.flags.items():
            if flag.help is None:
                text = help_of(options.cls, field_name)
                assert text[1:40] in helps[flag.param_name], (command, field_name)

"""Method options from the command line (`--option KEY=VALUE`, `--method-config FILE.yaml`).

A method-config file is either a results folder's `config.yaml` (its `method` and `options`) or a
mapping `methods: {NAME: {KEY: VALUE}}` (a benchmark folder's `config.yaml`). `--option KEY=VALUE`
sets KEY for every chosen method that has it, `--option METHOD.KEY=VALUE` for one; a value is read
as YAML (`20`, `0.5`, `true`, `null`). Later sources win: defaults, the file, then the options.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from ..errors import ConfigError, DataError
from .method import canonical_names, method_options, method_spec


def read_method_config(path: str | Path) -> dict[str, dict]:
    """{method: options} from a method-config file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as error:
        raise DataError(path, f"cannot read the method config ({error.strerror})") from None
    except yaml.YAMLError as error:
        raise DataError(path, f"not valid YAML ({str(error).splitlines()[0]})") from None
    if isinstance(data, dict) and isinstance(data.get("methods"), dict):
        methods = data["methods"]
    elif isinstance(data, dict) and "method" in data:
        methods = {data["method"]: data.get("options") or {}}
    else:
        raise DataError(path, "a method config holds `method` and `options`, or `methods: {NAME: {KEY: VALUE}}`")
    for name, options in methods.items():
        method_spec(str(name))  # an unknown method is one line
        if not isinstance(options, dict):
            raise DataError(path, f"the options of method {name} are not a mapping")
    return dict(zip(canonical_names([str(name) for name in methods]), (dict(o) for o in methods.values())))


def parse_assignment(text: str) -> tuple[str | None, str, object]:
    """(method or None, key, value) of `KEY=VALUE` or `METHOD.KEY=VALUE`."""
    target, sep, raw = text.partition("=")
    if not sep or not target.strip():
        raise ConfigError(f"--option {text!r}: expected KEY=VALUE or METHOD.KEY=VALUE")
    method, _, key = target.strip().rpartition(".")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        value = raw
    return (method or None), key, value


def chosen_options(
    methods: list[str], assignments: list[str] | None = None, config_file: str | Path | None = None, **flags
) -> dict[str, dict]:
    """The options of each chosen method, validated: the file's, then `assignments`; `flags` (KEY:
    value, e.g. from `--init`) set a key in every method that has it and are ignored where None."""
    from_file = read_method_config(config_file) if config_file else {}
    options = {name: dict(from_file.get(name, {})) for name in methods}
    for key, value in flags.items():
        if value is None:
            continue
        takers = [name for name in methods if key in method_spec(name).options.model_fields]
        if not takers:
            raise ConfigError(f"--{key.replace('_', '-')}: none of the methods {', '.join(methods)} takes it")
        for name in takers:
            options[name][key] = value
    for text in assignments or []:
        method, key, value = parse_assignment(text)
        if method is not None:
            if method not in methods:
                raise ConfigError(f"--option {text!r}: method {method} is not among {', '.join(methods)}")
            targets = [method]
        else:
            targets = [name for name in methods if key in method_spec(name).options.model_fields]
            if not targets:  # let the first method name the fault: an unknown key, with its options listed
                targets = methods[:1]
        for name in targets:
            options[name][key] = value
    for name in methods:
        method_options(name, options[name])  # one line naming the method and the key
    return options

"""The RL hyperparameters: ``sac.yml``, ``td3.yml``, ``ppo.yml`` beside this module, read here.

Each file is an rl_zoo3 hyperparameter file (``python -m rl_zoo3.train --conf-file
train/zoo/sac.yml`` reads it unchanged) with one entry per registered env id, and the same
entry is what ``pendular train-rl`` trains with by default (:func:`zoo_entry`), so the
settings live in one place.  The part of rl_zoo3's format this package reads:

- ``n_timesteps``: the default training budget; ``policy``: ``MlpPolicy``; ``n_envs``;
- ``env_wrapper``: exactly one wrapper, ``pendular.train.rl_wrappers.training_stack``, whose
  keywords are :class:`~pendular.train.rl_wrappers.WrapperConfig` fields (train-rl's wrapper
  defaults for that env);
- ``noise_type`` (``normal`` or ``ornstein-uhlenbeck``) and ``noise_std``: action noise on the
  [-1, 1] action scale (off-policy algorithms);
- ``policy_kwargs`` as a mapping, or as rl_zoo3's ``"dict(key=value, ...)"`` text with literal
  values (read with :func:`ast.literal_eval`, never ``eval``);
- ``learning_rate``, ``clip_range`` and ``clip_range_vf``: a number, or rl_zoo3's linear
  schedule ``"lin_<v>"`` (:func:`linear_schedule`: ``v`` times SB3's progress remaining, 1 at
  the start, 0 at the end, as rl_zoo3's ``linear_schedule``);
- every other key is an SB3 keyword of the algorithm.

Keys of rl_zoo3 that train-rl does not implement (``normalize``, ``frame_stack``, ``callback``,
other text values, ...) are refused by name rather than silently dropped.  rl_zoo3 reads any
``"<name>_<v>"`` as linear (it splits at the one ``_`` and ignores the name); only ``lin`` is
read here, and ``v`` must be a finite number > 0.
"""

from __future__ import annotations

import ast
import copy
import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: the algorithms with a file here (``<algo>.yml``)
ZOO_ALGOS = ("sac", "td3", "ppo")
#: the one env_wrapper the files may name: train-rl's own training stack
TRAINING_STACK = "pendular.train.rl_wrappers.training_stack"
#: rl_zoo3 keys that train-rl does not implement
UNSUPPORTED = ("normalize", "frame_stack", "callback", "vec_env_wrapper", "monitor_kwargs", "env_kwargs")
#: keys whose text rl_zoo3 reads as a schedule (``"lin_<v>"`` here: :func:`linear_schedule`)
SCHEDULES = ("learning_rate", "clip_range", "clip_range_vf")
#: keys whose text values rl_zoo3 turns into classes (not read here)
NO_TEXT = ("replay_buffer_class", "replay_buffer_kwargs")


def zoo_file(algo: str) -> Path:
    """The hyperparameter file of ``algo`` (``train/zoo/<algo>.yml``)."""
    if algo not in ZOO_ALGOS:
        raise ValueError(f"algo must be one of {list(ZOO_ALGOS)}, got {algo!r}")
    return Path(__file__).parent / f"{algo}.yml"


def _read(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise ValueError(f"zoo file {str(path)!r}: no such file (an rl_zoo3 hyperparameter file)")
    return _parse(str(path.resolve()), path.stat().st_mtime_ns)


@functools.cache
def _parse(path: str, mtime_ns: int) -> dict[str, Any]:
    """The YAML of ``path`` (cached per file and modification time)."""
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} must map env ids to hyperparameters, got {type(data).__name__}")
    return data


@dataclass(frozen=True)
class ZooEntry:
    """One env's entry of a zoo file, split into what train-rl does with each part."""

    algo: str
    env_id: str
    #: the default training budget [env steps]
    n_timesteps: int
    #: WrapperConfig fields given to the training stack (train-rl's wrapper defaults)
    wrapper_options: dict[str, Any]
    #: SB3 keywords plus ``n_envs``, ``noise_type`` and ``noise_std`` (train-rl's hparams)
    hparams: dict[str, Any]


def zoo_entry(algo: str, env_id: str, path: str | Path | None = None) -> ZooEntry:
    """The entry of ``env_id`` in ``path`` (default: ``train/zoo/<algo>.yml``), checked
    (``ValueError`` naming the file and the key for anything train-rl cannot follow)."""
    path = zoo_file(algo) if path is None else Path(path)
    data = _read(path)
    if env_id not in data:
        raise ValueError(
            f"{path} has no entry for {env_id!r} (it has {sorted(data)}); add `{env_id}:` with `<<: *{algo}` "
            "(README, 'Adding a robot')"
        )
    return parse_entry(algo, env_id, data[env_id], f"{path} [{env_id}]")


def parse_entry(algo: str, env_id: str, values: Any, where: str) -> ZooEntry:
    """One rl_zoo3 hyperparameter mapping (a zoo file's entry, or the ``config.yml`` rl_zoo3 saves
    in a run) as a :class:`ZooEntry`; ``where`` names it in errors."""
    if not isinstance(values, dict):
        raise ValueError(f"{where}: must be a mapping of hyperparameters, got {values!r}")
    entry = copy.deepcopy(dict(values))
    for key in UNSUPPORTED:
        if key in entry:
            raise ValueError(f"{where}: {key!r} is an rl_zoo3 option that train-rl does not implement")
    for key in NO_TEXT:
        if isinstance(entry.get(key), str):
            raise ValueError(f"{where}: {key} {entry[key]!r}: text values of {key} are not read here")
    for key in SCHEDULES:
        if key in entry:
            try:
                linear_schedule(entry[key], key)  # checked here; the text stays in hparams (JSON)
            except ValueError as exc:
                raise ValueError(f"{where}: {exc}") from None
    steps = entry.pop("n_timesteps", None)
    if isinstance(steps, bool) or not isinstance(steps, (int, float)) or steps < 1 or steps != int(steps):
        raise ValueError(f"{where}: n_timesteps must be a positive integer, got {steps!r}")
    policy = entry.pop("policy", None)
    if policy != "MlpPolicy":
        raise ValueError(f"{where}: policy must be 'MlpPolicy', got {policy!r}")
    options = _wrapper_options(entry.pop("env_wrapper", None), where)
    if isinstance(entry.get("policy_kwargs"), str):
        entry["policy_kwargs"] = _dict_text(entry["policy_kwargs"], f"{where}: policy_kwargs")
    if "noise_std" in entry and entry.get("noise_type") is None:
        raise ValueError(f"{where}: noise_std needs a noise_type ('normal' or 'ornstein-uhlenbeck')")
    return ZooEntry(algo=algo, env_id=env_id, n_timesteps=int(steps), wrapper_options=options, hparams=entry)


def linear_schedule(value: Any, name: str) -> Any:
    """rl_zoo3's spelling of a linearly decaying hyperparameter: ``"lin_3e-4"`` -> a function
    of SB3's progress_remaining (1 at the start, 0 at the end) giving ``3e-4 * progress``, as
    rl_zoo3's ``linear_schedule``; anything but text is returned unchanged."""
    if not isinstance(value, str):
        return value
    kind, _, number = value.partition("_")
    try:
        # one "_" only, as rl_zoo3 splits (float() would take "1_0" as 10)
        start = float(number) if kind == "lin" and "_" not in number else math.nan
    except ValueError:
        start = math.nan
    if not (math.isfinite(start) and start > 0):
        raise ValueError(f"hparam {name} must be a number or 'lin_<number > 0>', got {value!r}")
    return functools.partial(_linear, start)


def _linear(start: float, progress_remaining: float) -> float:
    return progress_remaining * start


def _wrapper_options(spec: Any, where: str) -> dict[str, Any]:
    """The keywords of the one ``env_wrapper`` entry, which must be :data:`TRAINING_STACK`
    (rl_zoo3's forms: a name, a list of names or of ``{name: kwargs}``)."""
    items = spec if isinstance(spec, list) else [spec]
    if len(items) != 1:
        raise ValueError(f"{where}: env_wrapper must be one entry, {TRAINING_STACK}, got {spec!r}")
    (item,) = items
    name, kwargs = next(iter(item.items())) if isinstance(item, dict) and len(item) == 1 else (item, {})
    if name != TRAINING_STACK or not isinstance(kwargs, (dict, type(None))):
        raise ValueError(f"{where}: env_wrapper must be {TRAINING_STACK} (with WrapperConfig keywords), got {spec!r}")
    return dict(kwargs or {})


def _dict_text(text: str, where: str) -> dict[str, Any]:
    """rl_zoo3's ``"dict(net_arch=[64, 64], ...)"`` with literal values, as a dict."""
    try:
        node = ast.parse(text.strip(), mode="eval").body
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict"):
            raise ValueError("not a dict(...) call")
        if node.args or any(k.arg is None for k in node.keywords):
            raise ValueError("only key=value arguments")
        return {str(k.arg): ast.literal_eval(k.value) for k in node.keywords}
    except (SyntaxError, ValueError) as exc:
        raise ValueError(
            f"{where} {text!r} must be a mapping or dict(key=literal, ...) (activation functions and other "
            f"code are not read here): {exc}"
        ) from None


# ---- run directories that rl_zoo3.train writes ----------------------------------------------------
@dataclass(frozen=True)
class ZooRun:
    """An rl_zoo3 log folder (``logs/<algo>/<env>_<n>/``): what it trained, and its model files.

    rl_zoo3 writes ``<env>.zip`` (the final model), ``best_model.zip`` (with evaluations) and
    ``<env>/config.yml`` and ``<env>/args.yml`` (the hyperparameters and command line, as
    ``OrderedDict`` YAML), ``<env>`` being the env id with ``/`` written ``-``.
    """

    folder: Path
    env_id: str
    env_kwargs: dict[str, Any]
    seed: int
    entry: ZooEntry
    #: {"final": <env>.zip, "best": best_model.zip}
    models: dict[str, Path]


def is_zoo_run(folder: Path) -> bool:
    """Whether ``folder`` looks like an rl_zoo3 log folder (a subfolder with args.yml and config.yml)."""
    return any((p / "args.yml").is_file() and (p / "config.yml").is_file() for p in _subfolders(folder))


def _subfolders(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []


def read_zoo_run(folder: str | Path) -> ZooRun:
    """The :class:`ZooRun` of an rl_zoo3 log folder (``ValueError`` naming what is missing)."""
    folder = Path(folder)
    params = [p for p in _subfolders(folder) if (p / "args.yml").is_file() and (p / "config.yml").is_file()]
    if len(params) != 1:
        raise ValueError(f"{folder} is not an rl_zoo3 run folder (one subfolder with args.yml and config.yml)")
    (params_dir,) = params
    args, config = (_read_saved_yaml(params_dir / name) for name in ("args.yml", "config.yml"))
    algo, env_id = args.get("algo"), args.get("env")
    if algo not in ZOO_ALGOS or not isinstance(env_id, str):
        raise ValueError(f"{params_dir / 'args.yml'}: algo {algo!r} / env {env_id!r}: need one of {list(ZOO_ALGOS)}")
    if isinstance(args.get("n_timesteps"), int) and args["n_timesteps"] > 0:
        config = {**config, "n_timesteps": args["n_timesteps"]}  # the -n the run was given
    entry = parse_entry(algo, env_id, config, str(params_dir / "config.yml"))
    models = {"final": folder / f"{params_dir.name}.zip", "best": folder / "best_model.zip"}
    seed = args.get("seed")
    return ZooRun(
        folder=folder,
        env_id=env_id,
        env_kwargs=dict(args.get("env_kwargs") or {}),
        seed=seed if isinstance(seed, int) and seed >= 0 else 0,
        entry=entry,
        models=models,
    )


def _read_saved_yaml(path: Path) -> dict[str, Any]:
    """A YAML mapping rl_zoo3 saved: plain, or an ``OrderedDict`` dump (read as a dict of its
    pairs; no other Python tag is accepted, so reading runs no code)."""
    import yaml

    class Loader(yaml.SafeLoader):
        pass

    def ordered(loader: yaml.SafeLoader, node: yaml.Node) -> dict[str, Any]:
        assert isinstance(node, yaml.SequenceNode)
        (pairs,) = loader.construct_sequence(node, deep=True)
        return {k: v for k, v in pairs}

    Loader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", ordered)
    try:
        data = yaml.load(path.read_text(), Loader=Loader)  # noqa: S506 (a SafeLoader with one constructor)
    except yaml.YAMLError as exc:
        raise ValueError(f"{path} is not a YAML file rl_zoo3 writes: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} must hold a mapping, got {type(data).__name__}")
    return data

"""Run configuration: nested dataclasses, read from and written to TOML.

A run folder's ``config.toml`` is the fully resolved :class:`RunConfig`; it alone is enough to
rerun the run. Unknown keys and wrongly typed values are errors, never silently ignored.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import tomli_w

from nsrl.agents import AGENT_SECTIONS, CONFIG_SECTIONS
from nsrl.errors import UsageError


@dataclass
class EnvConfig:
    """Which env, and how its hidden parameter moves."""

    id: str = "nsrl/Nav2D-v0"
    """An nsrl env id (``nsrl envs``) or any gymnasium id."""
    hidden: list[str] = field(default_factory=list)
    """Hidden parameters: ``NAME=LOW:HIGH`` (gymnasium envs) or an nsrl env's names; empty = defaults."""
    dynamics: str = "low"
    """Task dynamics: ``low``/``high`` or a change probability in [0, 1]."""
    uncertainty: str = "mid"
    """Task uncertainty: ``low``/``mid``/``high`` or an autocorrelation in [0, 1]."""
    task: list[float] = field(default_factory=list)
    """A fixed task (one value per hidden parameter); empty = the process moves."""
    reset_each_episode: bool = False
    """Redraw the hidden value at every reset instead of running on across episodes."""
    change_at: str = "step"
    """When the hidden process moves: ``step`` (after every env step, the paper's setting) or
    ``episode`` (only at resets, so ``v`` is constant within an episode: LILAC's DP-MDP)."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for the base env's constructor / ``gymnasium.make``."""


@dataclass
class TrainConfig:
    """The training loop."""

    steps: int = 50_000
    """Env steps of training."""
    seed: int = 0
    """Seeds the env, the hidden process, the networks and the replay sampling."""
    checkpoint_every: int = 10_000
    """Checkpoint at the first episode end after every this many steps (and at the end)."""
    eval_every: int = 0
    """Evaluate every this many steps (at the next episode end); 0 = never."""
    eval_episodes: int = 5
    """Deterministic episodes per evaluation."""
    log_every: int = 1000
    """Steps between TensorBoard/progress log lines."""
    threads: int = 1
    """torch intra-op threads. 1 (default): runs side by side never slow each other (two
    2-thread runs on two cores slow each other several-fold: docs/performance.md#threads);
    0 = one per available core, at most 2 (a little faster for a run alone)."""
    matmul_precision: str = "highest"
    """``highest`` = exact fp32 matmuls; ``medium`` lets oneDNN use bf16 inside them, which it does
    on AMX CPUs only (elsewhere they stay fp32; the run's provenance says which)."""
    device: str = "cpu"
    """Where the networks, their updates and the replay buffers live: ``cpu``, or ``cuda``
    (``cuda:N``) where torch has a CUDA device (agents ``sac`` and ``oracle``). Weights are drawn
    and random numbers made on the CPU either way, so a seed starts the same on every device."""

    ADDED_KEYS: ClassVar[dict[str, Any]] = {"device": "cpu"}
    """What runs saved before these keys existed were made with (read when they resume)."""


class RunConfig:
    """Everything that defines a run: ``agent``, ``env``, ``train``, and one section per config
    registered by an agent (``sac``, ``tde``, ``ogd``, ``lilac``, ...: see
    :func:`nsrl.agents.register_agent`). Sections are attributes (``cfg.sac.lr``); nothing here
    names an agent's section, so an agent registered later brings its own.

    Example:
        >>> cfg = RunConfig(agent="sac")
        >>> cfg.sac.batch_size
        256
    """

    def __init__(
        self,
        agent: str = "sac",
        env: EnvConfig | None = None,
        train: TrainConfig | None = None,
        **sections: Any,
    ) -> None:
        unknown = set(sections) - set(CONFIG_SECTIONS)
        if unknown:
            raise UsageError(f"config: unknown section {sorted(unknown)[0]!r}; {_known_sections()}")
        self.agent = agent
        self.env = env if env is not None else EnvConfig()
        self.train = train if train is not None else TrainConfig()
        object.__setattr__(self, "sections", {
            name: sections[name] if sections.get(name) is not None else cls()
            for name, cls in CONFIG_SECTIONS.items()
        })

    sections: dict[str, Any]

    def __getattr__(self, name: str) -> Any:  # only for names not found the usual way
        sections = self.__dict__.get("sections", {})
        if name in sections:
            return sections[name]
        if name in CONFIG_SECTIONS:  # registered after this config was made
            sections[name] = CONFIG_SECTIONS[name]()
            return sections[name]
        raise AttributeError(f"RunConfig has no section {name!r}; {_known_sections()}")

    def __setattr__(self, name: str, value: Any) -> None:
        if name in CONFIG_SECTIONS:
            self.sections[name] = value
        else:
            object.__setattr__(self, name, value)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RunConfig) and to_dict(self) == to_dict(other)

    def __repr__(self) -> str:
        parts = [f"agent={self.agent!r}", f"env={self.env!r}", f"train={self.train!r}"]
        parts += [f"{k}={v!r}" for k, v in self.sections.items()]
        return f"RunConfig({', '.join(parts)})"

    def __copy__(self) -> RunConfig:
        return RunConfig(self.agent, self.env, self.train, **self.sections)

    def __deepcopy__(self, memo: dict[int, Any]) -> RunConfig:
        import copy

        return RunConfig(self.agent, copy.deepcopy(self.env, memo), copy.deepcopy(self.train, memo),
                         **copy.deepcopy(self.sections, memo))

    def agent_sections(self) -> tuple[str, ...]:
        """The sections this run's agent reads (all of them for an agent not registered)."""
        return AGENT_SECTIONS.get(self.agent, tuple(self.sections))


def _known_sections() -> str:
    return f"sections: {', '.join(['agent', 'env', 'train', *CONFIG_SECTIONS])}"


def to_dict(cfg: Any, keep_none: bool = False) -> dict[str, Any]:
    """A TOML-writable dict (``None`` values dropped, since TOML has no null; ``keep_none`` keeps
    them, for a template of every setting)."""

    def clean(x: Any) -> Any:
        if keep_none:
            return x
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items() if v is not None}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x

    if isinstance(cfg, RunConfig):
        data = {"agent": cfg.agent}
        data.update({k: dataclasses.asdict(v) for k, v in (("env", cfg.env), ("train", cfg.train))})
        data.update({k: dataclasses.asdict(v) for k, v in cfg.sections.items()})
        return clean(data)
    return clean(dataclasses.asdict(cfg))


def _coerce(value: Any, typ: Any, where: str) -> Any:
    origin = typing.get_origin(typ)
    if dataclasses.is_dataclass(typ):
        if not isinstance(value, dict):
            raise UsageError(f"config: [{where}] must be a table")
        return from_dict(typ, value, where)
    if origin in (types.UnionType, typing.Union):
        args = [a for a in typing.get_args(typ) if a is not type(None)]
        if value is None:
            return None
        for a in args:
            try:
                return _coerce(value, a, where)
            except UsageError:
                continue
        raise UsageError(f"config: {where} has a bad value {value!r}")
    if origin is list:
        (item,) = typing.get_args(typ)
        if not isinstance(value, list | tuple):
            raise UsageError(f"config: {where} must be a list")
        return [_coerce(v, item, where) for v in value]
    if origin is tuple:  # tuple[X, ...]
        item = typing.get_args(typ)[0]
        if not isinstance(value, list | tuple):
            raise UsageError(f"config: {where} must be a list")
        return tuple(_coerce(v, item, where) for v in value)
    if origin is dict or typ is dict:
        if not isinstance(value, dict):
            raise UsageError(f"config: {where} must be a table")
        return dict(value)
    if typ is float and isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if typ is str and isinstance(value, int | float) and not isinstance(value, bool):
        return str(value)  # e.g. dynamics = 0.05
    if typ in (int, str, bool) and type(value) is typ:
        return value
    if typ is Any:
        return value
    raise UsageError(f"config: {where} must be {getattr(typ, '__name__', typ)}, got {value!r}")


def from_dict(cls: type, data: dict[str, Any], where: str = "") -> Any:
    """Build dataclass ``cls`` (or :class:`RunConfig`) from ``data``, rejecting unknown keys and bad
    types."""
    if cls is RunConfig:
        return _run_config_from_dict(data)
    hints = typing.get_type_hints(cls)
    renamed = getattr(cls, "RENAMED_KEYS", {})  # keys of earlier versions, read as their new names
    data = {renamed.get(k, k): v for k, v in data.items()}
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        prefix = f"[{where}] " if where else ""
        raise UsageError(f"config: unknown key {prefix}{sorted(unknown)[0]!r}")
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}" if where else k) for k, v in data.items()}
    return cls(**kwargs)


def _run_config_from_dict(data: dict[str, Any]) -> RunConfig:
    kinds: dict[str, Any] = {"env": EnvConfig, "train": TrainConfig, **CONFIG_SECTIONS}
    parts: dict[str, Any] = {}
    for key, value in data.items():
        if key == "agent":
            parts["agent"] = _coerce(value, str, "agent")
        elif key in kinds:
            parts[key] = _coerce(value, kinds[key], key)
        else:
            raise UsageError(f"config: unknown key {key!r}; {_known_sections()}")
    return RunConfig(**parts)


def _added_keys(data: dict[str, Any]) -> list[tuple[str, dict[str, Any], dict[str, Any]]]:
    """``(dotted name, table, ADDED_KEYS)`` for each table of ``data`` whose config class (a
    section, or a dataclass field of one, such as ``tde.fit``) names keys added to nsrl later."""
    kinds: dict[str, Any] = {"env": EnvConfig, "train": TrainConfig, **CONFIG_SECTIONS}
    out = []
    for key, section in data.items():
        cls = kinds.get(key)
        if not isinstance(section, dict) or cls is None:
            continue
        out.append((key, section, getattr(cls, "ADDED_KEYS", {})))
        for f in dataclasses.fields(cls):  # its tables: fields whose default is a config class
            table, kind = section.get(f.name), f.default_factory
            if isinstance(table, dict) and isinstance(kind, type) and dataclasses.is_dataclass(kind):
                out.append((f"{key}.{f.name}", table, getattr(kind, "ADDED_KEYS", {})))
    return out


def fill_added_keys(data: dict[str, Any]) -> dict[str, Any]:
    """A run folder's saved config with the keys added to nsrl after it was written filled in with
    the values that run was made with (each section's ``ADDED_KEYS``, and those of its tables such
    as ``tde.fit``), so it resumes as it began."""
    for _, table, added in _added_keys(data):
        for k, v in added.items():
            table.setdefault(k, v)
    return data


def added_keys_missing(path: str | Path) -> set[str]:
    """The ``section.key`` names a saved config at ``path`` predates (see :func:`fill_added_keys`)."""
    data = tomllib.loads(Path(path).read_text())
    return {f"{name}.{k}" for name, table, added in _added_keys(data) for k in added if k not in table}


def read_toml(path: str | Path, what: str = "config file") -> dict[str, Any]:
    """The TOML file ``path`` as a dict; one-line errors naming ``what`` for a missing or malformed one."""
    p = Path(path)
    if not p.is_file():
        raise UsageError(f"{what} {str(p)!r} not found")
    try:
        return tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"malformed TOML in {p}: {e}") from None


def load_config(path: str | Path, saved: bool = False) -> RunConfig:
    """The config in TOML file ``path``; ``saved``: a run folder's own (see :func:`fill_added_keys`)."""
    data = read_toml(path)
    return from_dict(RunConfig, fill_added_keys(data) if saved else data)


def read_settings(cfg: RunConfig) -> dict[str, Any]:
    """``to_dict(cfg)`` of agent, env, train and the sections its agent reads: the settings that
    decide a run (the other sections are never looked at)."""
    keep = {"agent", "env", "train", *cfg.agent_sections()}
    return {k: v for k, v in to_dict(cfg).items() if k in keep}


def seedless(cfg: RunConfig) -> str:
    """What decides a run but its seed (runs with equal ``seedless`` can train as one pack)."""
    other = copy.deepcopy(cfg)
    other.train.seed = 0
    return dump_config(other)


def dump_config(cfg: RunConfig) -> str:
    """The TOML of ``read_settings(cfg)`` (loading the file gives the other sections' defaults back)."""
    return tomli_w.dumps(read_settings(cfg))


def set_dotted(data: dict[str, Any], dotted: str, value: Any, label: str,
               template: dict[str, Any] | None = None) -> None:
    """Set ``data[a][b][c] = value`` for ``dotted = "a.b.c"``: the one setter of a dotted config key
    (``--set``, a sweep's grid). With ``template`` (a full config as a dict) the setting must exist
    there; without it, the sections must exist in ``data`` (an unknown leaf is refused later, when
    the config is built). ``label`` names the input in the one-line error."""
    *sections, leaf = dotted.split(".")
    node, tnode = data, template if template is not None else data
    for sec in sections:
        if not isinstance(tnode.get(sec), dict):
            raise UsageError(f"{label} is not a config setting (no section {sec!r})")
        tnode = tnode[sec]
        node = node.setdefault(sec, {})
    if template is not None and leaf not in tnode:
        raise UsageError(f"{label} is not a config setting")
    node[leaf] = copy.deepcopy(value)

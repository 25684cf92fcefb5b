"""The paper's claims as data: each figure, its panels, and the contrasts its text states."""

from __future__ import annotations

from dataclasses import dataclass

UNCERTAINTY_ORDER = ("low", "mid", "high")


@dataclass(frozen=True)
class Contrast:
    """Two groups of runs, each picked by the values it has (``agent``, ``panel``, ``dynamics``,
    ``uncertainty``): ``ref`` is the base of the percentage."""

    ref: tuple[tuple[str, str], ...]
    new: tuple[tuple[str, str], ...]


@dataclass(frozen=True)
class Claim:
    text: str
    paper: float | None  # the paper's percentage; 0 for "no significant degradation"
    paper_text: str
    sign: int  # +1: gain of new over ref; -1: drop from ref to new
    contrasts: tuple[Contrast, ...]


@dataclass(frozen=True)
class Figure:
    name: str
    caption: str  # the paper's caption
    kind: str  # "curves" or "bars"
    panels: tuple[str, ...]
    claims: tuple[Claim, ...] = ()
    notes: tuple[str, ...] = ()


def sel(**values: str) -> tuple[tuple[str, str], ...]:
    return tuple(sorted(values.items()))


def gain(text: str, paper: float | None, new: str, ref: str, cells: list[dict[str, str]]) -> Claim:
    """Agent ``new`` over agent ``ref``, averaged over ``cells``."""
    shown = "-" if paper is None else f"+{paper:g}%"
    return Claim(text, paper, shown, +1,
                 tuple(Contrast(sel(agent=ref, **c), sel(agent=new, **c)) for c in cells))


def drop(text: str, paper: float | None, agent: str, key: str, lo: str, hi: str,
         cells: list[dict[str, str]]) -> Claim:
    """How much ``agent`` loses from ``key = lo`` to ``key = hi``, averaged over ``cells``."""
    shown = "no significant drop" if paper == 0 else "-" if paper is None else f"{paper:g}%"
    return Claim(text, paper, shown, -1,
                 tuple(Contrast(sel(agent=agent, **{key: lo}, **c), sel(agent=agent, **{key: hi}, **c))
                       for c in cells))


#: The bounds whose drops are shown beside the paper's agents': how much the env itself gets harder.
REFERENCE_AGENTS = ("sac", "oracle")


def _grid_claims(panel: str, unc_drops: dict[str, float]) -> tuple[Claim, ...]:
    """The paper's drops for its agents, then the same drops of ``sac`` and ``oracle`` (no paper value):
    an agent's drop means robustness only beside what the change of condition does to the bounds."""
    # (agent, label, the paper's uncertainty drop, the paper's dynamics drop: 0 = "no significant drop")
    rows = [(a, f"`{a}`", paper, 0.0) for a, paper in unc_drops.items()]
    rows += [(a, f"`{a}` (reference)", None, None) for a in REFERENCE_AGENTS]
    unc = [drop(f"{label}: drop from low to high task uncertainty, mean over low and high dynamics",
                paper, agent, "uncertainty", "low", "high",
                [{"panel": panel, "dynamics": d} for d in ("low", "high")])
           for agent, label, paper, _ in rows]
    dyn = [drop(f"{label}: drop from low to high task dynamics, mean over low, mid and high uncertainty",
                paper, agent, "dynamics", "low", "high",
                [{"panel": panel, "uncertainty": u} for u in UNCERTAINTY_ORDER])
           for agent, label, _, paper in rows]
    return (*unc, *dyn)


FIGURES: dict[str, Figure] = {
    "fig3": Figure(
        "fig3", "Performance in non-stationary environments (2-d navigation, minitaur)", "curves",
        ("nav2d", "minitaur"),
        (gain("`tde-ogd` over `lilac`, mean of Nav2D and Minitaur", 46.4, "tde-ogd", "lilac",
              [{"panel": "nav2d"}, {"panel": "minitaur"}]),
         gain("`tde-ogd` over `lilac`, Nav2D", None, "tde-ogd", "lilac", [{"panel": "nav2d"}]),
         gain("`tde-ogd` over `lilac`, Minitaur", None, "tde-ogd", "lilac", [{"panel": "minitaur"}])),
        ("The paper's \"46.4% improvement on average over LILAC\" is read here as the mean of the two"
         " panels' gains of the final score; the abstract says \"up to 46.4%\", and the paper does not"
         " say over what it averages (its Fig. 7 claim, on one env, is also \"on average\").",
         "Nav2D at high dynamics and high uncertainty (`configs/nav2d_high_uncertainty.toml`); Minitaur"
         " with the base mass redrawn per episode (`configs/minitaur.toml`), the setting in which the"
         " `oracle` was shown to beat `sac` (from 2x10^5 steps on).",
         "`lstm-sac` is not in the paper: the generic recurrent baseline a reviewer asks for.")),
    "fig4": Figure(
        "fig4", "Various condition tests in 2-d navigation", "bars", ("nav2d",),
        _grid_claims("nav2d", {"tde-ogd": 17.3, "lilac": 62.1}),
        ("Task dynamics: the change probability per step (low 0.01, high 0.1); task uncertainty: the"
         " autocorrelation of successive values (low 0.9, mid 0.5, high 0).",)),
    "fig5": Figure(
        "fig5", "Effects of TDE and OGD", "bars", ("nav2d",),
        tuple(gain(f"`tde-ogd` over `{other}`, {u} uncertainty", paper, "tde-ogd", other,
                   [{"panel": "nav2d", "uncertainty": u}])
              for other, papers in (("te-ogd", (6.2, 14.4, 18.6)), ("tde", (6.2, 8.3, 10.1)))
              for u, paper in zip(UNCERTAINTY_ORDER, papers, strict=True)),
        ("At high task dynamics (the paper does not say which). The paper's 6.2% at low uncertainty is"
         " stated \"over the others\", i.e. over both variants.",)),
    "fig7": Figure(
        "fig7", "Performance in Airsim-based drone flying environments", "curves", ("drone",),
        (gain("`tde-ogd` over `lilac`", 67.4, "tde-ogd", "lilac", [{"panel": "drone"}]),),
        ("DroneWind stands in for AirSim (docs/envs/drone.md), at high dynamics and high"
         " uncertainty (`configs/drone_wind.toml`).",
         "`lstm-sac` is not in the paper: the generic recurrent baseline a reviewer asks for.")),
    "fig8": Figure(
        "fig8", "Various condition tests in Airsim-based drone flying environments", "bars", ("drone",),
        _grid_claims("drone", {"tde-ogd": 8.6, "lilac": 12.28}),
        ("DroneWind stands in for AirSim (docs/envs/drone.md).",)),
}



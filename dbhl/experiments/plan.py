"""The paper's experiments as arms (a task + learner settings) x seeds, run in stages.

    table1                 DBHL, DBHL w/o Upper, URG                        (Table I)
    ablation zmp           DBHL, DBHL w/o ZMP reward                        (Fig. 4, 5)
    ablation vectorization DBHL with the reward-vector critic, single head  (Fig. 6)
    ablation action-noise  DBHL with sigma_AN = 0, 0.01, 0.03, 0.1          (Fig. 7)

Each (arm, seed) is a training run under `<out>/runs/<arm>/seed<k>` and its evaluation under
`<out>/eval/<arm>/seed<k>`; a stage that has its output is skipped, a training run that has
checkpoints resumes from the newest one, so an interrupted experiment continues where it
stopped when the same command is run again.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from dbhl.errors import check_choice


@dataclass(frozen=True)
class Arm:
    name: str  # the label in tables and plots
    task: str
    value_heads: str | None = None
    learner_overrides: dict[str, str] = field(default_factory=dict)


EXPERIMENTS: dict[str, tuple[Arm, ...]] = {
    "table1": (Arm("DBHL", "dbhl"), Arm("DBHL w/o Upper", "dbhl-no-upper"), Arm("URG", "urg")),
    "zmp": (Arm("DBHL", "dbhl"), Arm("DBHL w/o ZMP", "dbhl-no-zmp")),
    "vectorization": (Arm("vector critic", "dbhl"),
                      Arm("single critic", "dbhl", value_heads="single")),
    "action-noise": tuple(Arm(f"sigma {s:g}", f"dbhl-noise-{s:g}") for s in
                          (0.0, 0.01, 0.03, 0.1)),
}
ABLATIONS = ("zmp", "vectorization", "action-noise")


def experiment_arms(name: str) -> tuple[Arm, ...]:
    check_choice("experiment", name, tuple(EXPERIMENTS))
    return EXPERIMENTS[name]


def slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-." else "_" for c in name.lower())

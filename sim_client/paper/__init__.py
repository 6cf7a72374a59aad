"""``sim_client paper``: every results table and figure of the paper, from one command.

For each scenario (the baseline and the ten sensitivity rows of the paper) and policy
(NeurADP, Myopic-ILP, HF-20/40/60, RF-20/40/60) it replays test days ``0 .. days-1``
(seed 0 by default: the days ``sim_client replay`` uses) and computes the day's upper
bound (:mod:`sim_client.bound`). Every finished day is stored in the results database as
it finishes, in runs tagged with a *paper key* (scenario parameters, policy, seed, ILP time
limit, NeurADP model version, bound version). A later call with the same key, cut off or
asking for more days, simulates only the days the database does not hold yet, so a run
interrupted with Ctrl-C goes on where it stopped. The code version is recorded per run, not
part of the key (the command's own output changes the working tree).

It then writes the tables, with the paper's figures beside them, into the marked section
``<!-- paper:begin -->`` … ``<!-- paper:end -->`` of ``--out`` (the rest of the file is left
as it is) and draws PNG figures under ``--figures`` with matplotlib (Agg backend).

NeurADP needs a model trained for the scenario: ``models/neuradp-<scenario>.pt``. Without
one the scenario's NeurADP cells read "no model".

Modules: :mod:`.config` (the paper's scenarios, policies, published figures and the run's
configuration), :mod:`.run` (the task pool and the results database as its cache),
:mod:`.tables` (the Markdown), :mod:`.figures` (the PNGs), :mod:`.command` (the Typer command).
"""

from sim_client.paper.command import paper, portable_command
from sim_client.paper.config import (
    BEGIN,
    BOUND,
    BOUND_VERSION,
    END,
    FLOOR_SCENARIOS,
    MODELS_DIR,
    PAPER_BASELINE,
    PAPER_BATTERY,
    PAPER_DELIVERY,
    PAPER_POLICIES,
    PAPER_ROWS,
    PAPER_SCENARIOS,
    PAPER_SEEN,
    REPO_ROOT,
    PaperConfig,
    PaperError,
    model_path,
    paper_figures,
    parse_list,
    scenario_of,
)
from sim_client.paper.figures import draw_figures
from sim_client.paper.run import PaperResult, Task, paper_key, run_paper, run_task, run_tasks, stored_days
from sim_client.paper.tables import Cell, cell, cost_table, render, scenario_table, summary_table, write_section

__all__ = [
    "BEGIN",
    "BOUND",
    "BOUND_VERSION",
    "END",
    "FLOOR_SCENARIOS",
    "MODELS_DIR",
    "PAPER_BASELINE",
    "PAPER_BATTERY",
    "PAPER_DELIVERY",
    "PAPER_POLICIES",
    "PAPER_ROWS",
    "PAPER_SCENARIOS",
    "PAPER_SEEN",
    "REPO_ROOT",
    "Cell",
    "PaperConfig",
    "PaperError",
    "PaperResult",
    "Task",
    "cell",
    "cost_table",
    "draw_figures",
    "model_path",
    "paper",
    "paper_figures",
    "paper_key",
    "parse_list",
    "portable_command",
    "render",
    "run_paper",
    "run_task",
    "run_tasks",
    "scenario_of",
    "scenario_table",
    "stored_days",
    "summary_table",
    "write_section",
]

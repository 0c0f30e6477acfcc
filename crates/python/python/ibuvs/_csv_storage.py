"""A search's Optuna storage rebuilt from its trial CSV (``python -m ibuvs.table5_search
--from-csv``): the shipped searches in ``docs/table5`` carry their CSVs, not their SQLite files
(binary, about 20 MB), so this is how a search continues on another machine.

Each CSV row is one study's trial (columns ``trial``, ``study``, ``value``, ``wall_s``,
``params_*``, then the trial's figures). A row is replayed as an enqueued trial: asked, its
parameters suggested by the search's own ``suggest`` (so each gets the distribution the search
declares; the parameters it then holds must be the row's), its figures and wall time set as
user attributes, told its value. The sampler sees what it would have seen in the original
storage: the complete trials' parameters, distributions and values in their order (failed
trials, which it ignores, are not in the CSV)."""

from __future__ import annotations

import csv
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

_INT = re.compile(r"-?\d+")


def parse_cell(text: str) -> Any:
    """A CSV cell as the value ``csv.DictWriter`` wrote: ``"True"``/``"False"`` a bool, an
    integer literal an int (Python writes every float with a point or an exponent), else a float
    where it parses as one, else the string. An empty cell is None (a missing or None figure:
    both are written empty)."""
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    if _INT.fullmatch(text):
        return int(text)
    try:
        return float(text)
    except ValueError:
        return text


def row_params(row: Mapping[str, Any]) -> dict[str, Any]:
    """A trial row's parameters (its ``params_*`` columns, prefix dropped); an empty cell is a
    parameter the trial did not draw (another study's, or a conditional one)."""
    return {c[len("params_"):]: x for c, x in row.items() if c.startswith("params_") and x is not None}


def read_trials(path: Path, keys: list[str]) -> dict[str, list[dict[str, Any]]]:
    """The CSV's rows per study key, in trial order; an error naming the file and row where a
    row's study is not one of ``keys``, its value is missing, or the studies' trials are not in
    lockstep (trial n of every study, n = 0, 1, ...)."""
    out: dict[str, list[dict[str, Any]]] = {k: [] for k in keys}
    with path.open(newline="") as f:
        for line, row in enumerate(csv.DictReader(f), start=2):
            k = row.get("study")
            if k not in out:
                raise ValueError(f"{path}: row {line}: study {k!r} is not one of {keys}")
            value = parse_cell(row.get("value", ""))
            if not isinstance(value, float):
                raise ValueError(f"{path}: row {line}: value {row.get('value')!r} is not a number")
            if parse_cell(row.get("trial", "")) != len(out[k]):
                raise ValueError(f"{path}: row {line}: trial {row.get('trial')!r} of {k}, expected "
                                 f"{len(out[k])} (a search's rows are its trials in order)")
            out[k].append({c: parse_cell(x) for c, x in row.items()})
    counts = {k: len(v) for k, v in out.items()}
    if len(set(counts.values())) != 1 or not counts[keys[0]]:
        raise ValueError(f"{path}: the studies hold {counts} trials; a search's studies are told in lockstep")
    return out


def rebuild(path: Path, storage: str, names: Mapping[str, str],
            suggest: Callable[[Any, str], object], search_wall_s: float | None) -> int:
    """Writes the trials of the CSV at ``path`` into new studies ``names[key]`` of ``storage``
    (an Optuna storage URL) and returns the trial count. ``suggest(trial, key)`` asks the trial
    for the key's parameters, as the search does. ``search_wall_s`` (the search's summed time, from
    its JSON) is kept as the first study's attribute, as the search keeps it."""
    import optuna

    trials = read_trials(path, list(names))
    for i, (k, name) in enumerate(names.items()):
        st = optuna.create_study(direction="minimize", study_name=name, storage=storage, load_if_exists=True)
        if st.get_trials(deepcopy=False):
            raise ValueError(f"{storage}: study {name} already holds trials; rebuild {path} into a new storage")
        for row in trials[k]:
            params = row_params(row)
            st.enqueue_trial(params)
            t = st.ask()
            suggest(t, k)
            if t.params != params:
                raise ValueError(f"{path}: trial {row['trial']} of {k}: the search suggests {t.params}, "
                                 f"the CSV holds {params} (a CSV of another search or version)")
            figures = {c: x for c, x in row.items() if x is not None and not c.startswith("params_")
                       and c not in ("trial", "study", "value", "wall_s")}
            t.set_user_attr("figures", figures)
            t.set_user_attr("wall_s", row.get("wall_s"))
            st.tell(t, row["value"])
        if i == 0 and search_wall_s is not None:
            st.set_user_attr("search_wall_s", float(search_wall_s))
    return len(trials[next(iter(names))])

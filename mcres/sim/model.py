"""A config made ready to run: its packing, engine tables and motion, built once and reused.

Every entry point (the simulator, a scenario, the report) starts from a :class:`Model`; a
notebook builds one and calls :func:`mcres.scenario` or :func:`mcres.simulate` on it as often
as it likes without packing or compiling again.
"""

from __future__ import annotations

import copy
from functools import cached_property
from pathlib import Path

import jax
import numpy as np
from pydantic import ValidationError

from ..config import Config, ConfigError, Policy
from ..engine.rules import recover
from ..engine.tables import Tables, build_tables
from ..geometry.packing import Packing, build_packing
from ..transits.flights import Flights, default_base, deployment
from ..transits.motion import Motion
from ..util.programs import RUN_FEW_TIMES


class Model:
    """A config with its packing, engine tables and motion, built once; the API's working object.

    ``recover_traced`` (the rules with their per-move records, jitted and vmapped over failed
    sets) is compiled on first use and kept, so repeated scenarios cost no new trace.
    """

    def __init__(self, config: Config, packing: Packing | None = None):
        """``packing``: the config's packing when the caller already has it (a design sweep
        packs each distinct geometry once, :mod:`mcres.sim.design`)."""
        self.config = config
        self.packing: Packing = packing if packing is not None else build_packing(config)
        self.tables: Tables = build_tables(self.packing)

    def with_run(self, **overrides) -> "Model":
        """This model with ``run`` fields replaced (:meth:`Config.with_run`): the packing,
        tables and compiled rules are shared, since ``run`` changes none of them."""
        config = self.config.with_run(**overrides)
        if config is self.config:
            return self
        other = copy.copy(self)
        other.config = config
        return other

    def with_policy(self, **changes) -> "Model":
        """This model under another ``policy`` (SPEC 10): the packing and tables are shared
        (a policy changes neither); the compiled rules are not, they depend on it."""
        try:
            policy = Policy.model_validate({**self.config.policy.model_dump(), **changes})
        except ValidationError as err:
            first = err.errors()[0]
            field = ".".join(str(p) for p in ("policy", *first["loc"]))
            message = "unknown key" if first["type"] == "extra_forbidden" else first["msg"]
            raise ConfigError(field, message.removeprefix("Value error, ")) from None
        if policy.selection == "arrival" and not self.config.timed:
            # As the config's own check (config/schema.py): no transit times, nothing to rank.
            raise ConfigError("policy.selection", "'arrival' needs transit times: set "
                              "transitions.enabled: true, or use 'nearest'")
        other = copy.copy(self)
        other.__dict__.pop("recover_traced", None)
        other.config = self.config.model_copy(update={"policy": policy})
        return other

    def failed_mask(self, failed) -> np.ndarray:
        """A bool mask over UAV ids from a list of ids; ConfigError (``--fail``) if one is out
        of range or listed twice."""
        n = self.packing.n_leaves
        ids = [int(u) for u in failed]
        for u in ids:
            if not 0 <= u < n:
                raise ConfigError("--fail", f"UAV id {u} is out of range 0..{n - 1}")
        if len(set(ids)) != len(ids):
            raise ConfigError("--fail", "a UAV id is listed twice")
        mask = np.zeros(n, dtype=bool)
        mask[ids] = True
        return mask

    @cached_property
    def recover_traced(self):
        """``(tables, masks (B, n)[, rows (B,)]) -> (Outcome, Trace)``, batched and jitted;
        under ``selection: arrival``, ``rows`` are the failure-phase indices (default 0, see
        :meth:`selection_row`)."""
        lending = self.config.policy.lending
        selection = self.selection
        # Compiled for its size: it runs for a command's few scenarios, and the rules are
        # integer arithmetic, the same at any optimisation level.
        if selection is None:
            return jax.jit(jax.vmap(lambda tables, failed: recover(tables, failed,
                                                                   lending=lending),
                                    in_axes=(None, 0)), compiler_options=RUN_FEW_TIMES)
        run = jax.jit(jax.vmap(lambda tables, sel, failed, row: recover(
            tables, failed, lending=lending, selection=sel, row=row), in_axes=(None, None, 0, 0)),
            compiler_options=RUN_FEW_TIMES)

        def traced(tables, failed, rows=None):
            rows = np.zeros(len(failed), np.int32) if rows is None else np.asarray(rows, np.int32)
            return run(tables, selection, failed, rows)
        return traced

    def arrival_ranks(self, cache: Path | None = None):
        """SPEC 10's arrival ranks under ``policy.selection: arrival`` (None under nearest),
        built on first use and shared by :meth:`with_policy` variants made after it: seconds
        with a fixed failure phase, minutes for a random one (one row per phase). ``cache``:
        a folder to take the keys from, or leave them in (:mod:`mcres.util.cache`)."""
        if self.config.policy.selection != "arrival":
            return None
        if "_arrival_ranks" not in self.__dict__:
            from ..engine.selection import build_selection
            from ..transits.selection import cached_selection_keys

            keys = cached_selection_keys(self.motion, self.packing.levels,
                                         self.packing.grid_shape(1), cache)
            self.__dict__["_arrival_ranks"] = build_selection(self.packing, self.tables, keys)
        return self.__dict__["_arrival_ranks"]

    @property
    def selection(self):
        """The rules' arrival ranks (:meth:`arrival_ranks`); None under nearest."""
        return self.arrival_ranks()

    def selection_row(self, phase: float) -> int:
        """The arrival ranks' row for level 1's phase ``phase`` at the failures: 0 with a
        fixed ``transitions.failure_phase`` (its only row), else the nearest grid phase."""
        if self.config.transitions.failure_phase is not None:
            return 0
        N = self.motion.phase_grid
        return int(round(phase / (2 * np.pi) * N)) % N

    @cached_property
    def motion(self) -> Motion:
        """What the transitions depend on (:class:`mcres.transits.motion.Motion`)."""
        return Motion.of(self.config, self.packing.leaf_side)

    @property
    def timed(self) -> bool:
        return self.config.timed

    def deployment(self) -> Flights:
        """The initial deployment from the base (:func:`mcres.transits.flights.deployment`)."""
        return deployment(self.motion, self.packing, default_base(self.config))

"""The base of every config model: frozen, no unknown keys; finite floats."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]

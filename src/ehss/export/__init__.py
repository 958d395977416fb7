"""Export of the package's controllers and plant: C99 sources and FMI 2.0 FMUs
(``ehss export``; docs/export.md)."""

from __future__ import annotations

from .codegen import controller_sources, plant_sources
from .translate import TranslationError, Translator

__all__ = ["controller_sources", "plant_sources", "TranslationError", "Translator"]

"""Tensegrity Studio's science: structures, dynamics, integration, control. No viser, no printing."""

from .model import State, Structure, StructureError

__all__ = ["State", "Structure", "StructureError"]

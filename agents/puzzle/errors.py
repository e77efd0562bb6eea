"""Errors of the puzzle agent."""

from __future__ import annotations


class PuzzleError(Exception):
    """Base class of all puzzle-agent errors."""


class PuzzleInputError(PuzzleError, ValueError):
    """The input (image, piece size, file) cannot be made into a puzzle."""


class ProposalError(PuzzleError, RuntimeError):
    """A TBR command does not fit the current state (e.g. commit without a proposal)."""

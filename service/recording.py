"""The stable import path of the recording reader: :class:`Recording` lives in
:mod:`service.diagnostics.recording`."""

from service.diagnostics.recording import Recording, Series, View, in_batches, played

__all__ = ["Recording", "Series", "View", "in_batches", "played"]

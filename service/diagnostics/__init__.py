"""What a person looks at to see what happened.

Rerun recordings of the motion service, in two processes: the
:mod:`~service.diagnostics.recorder` observes the service and sends batches of arrays to
the :mod:`~service.diagnostics.writer`, a child process that writes them to rerun in the
:mod:`~service.diagnostics.schema`'s entities with the
:mod:`~service.diagnostics.blueprint`'s layout. A recording is read back by
:mod:`~service.diagnostics.recording` (the one module that knows rerun's read API) and
summarised by :mod:`~service.diagnostics.inspect` (``prrs inspect``). Offline, for the
model: :mod:`~service.diagnostics.plots` (workspace slices, force plots) and
:mod:`~service.diagnostics.paper_cases` (the paper's two cases through both dynamics
models).
"""

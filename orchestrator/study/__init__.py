"""Studies: many points (a sweep, random moves, or both) run on worker processes or Dask, resumable, and what they
write at the end. From the ground up: ``folder`` (the study folder's layout), ``point`` (one point in a worker),
``batching``, ``dask_engine`` and ``engines`` (where points run), ``loop`` (``run_sweep``), ``tables``,
``summary``, ``figures``, ``report`` and ``write`` (``write_study``); ``progress`` is the progress line."""

"""Many jobs at once: one isolated task per log, on this machine or on a Dask cluster
(``iacli detect LOG... --scheduler``). Above the reports (a task writes its log's report),
below the CLI (docs/architecture.md)."""

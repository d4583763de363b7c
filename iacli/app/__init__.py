"""Use cases: run a job (scale a trajectory, detect collisions in a log) and return a result
object. Above the jobs (scaling, detection, calibration), below reports and the CLI: a use
case never renders, writes a report or knows about options (docs/architecture.md)."""

"""Hosting the cell: the event bus, the hosted cell and its commands, the job
runner, pacing against the wall clock, and the scenario folder. No FastAPI."""

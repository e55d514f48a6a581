"""Scripted protocol sessions: a line-oriented script format (``FORMAT.md``) and its Python API.

``Session`` (``api``) carries out every script command as a method; ``parser`` turns a
script into typed steps; ``runner`` dispatches them, stops at the first failed expectation
with its line number and can record frame CRCs so a replay is checked bit for bit.
"""

from station.sessions.api import Session, SessionStats
from station.sessions.parser import Step, parse_script
from station.sessions.runner import RunResult, load_script, run_text

__all__ = [
    "Session",
    "SessionStats",
    "Step",
    "parse_script",
    "RunResult",
    "load_script",
    "run_text",
]

"""Named workflows over the pipeline's stages, cached by config hash, with a report
(docs/design.md §8). Public API: `run_stages`, `status`, `Stage`, `paper_stages`, `write_report`.
"""

from .paper import paper_stages
from .stages import Stage, StageContext, StageFailed, run_stages, status

__all__ = ["Stage", "StageContext", "StageFailed", "paper_stages", "run_stages", "status"]

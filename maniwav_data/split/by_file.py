"""``--by file``: one episode per recording, its chapters joined."""

from __future__ import annotations

from maniwav_data.store.workspace import Recording, Workspace

from .common import Candidate, Proposal


def propose(ws: Workspace, recordings: list[Recording]) -> Proposal:
    """Every frame of every recording as one candidate."""
    del ws
    return Proposal(
        candidates=[
            Candidate(r.recording_id, 0, r.n_frames, label="whole recording") for r in recordings
        ]
    )

"""``/api/jobs/{id}``: an ingest job's state and progress, once or as Server-Sent Events."""
from __future__ import annotations

import asyncio
import json
import time

from fastapi import APIRouter, Depends, HTTPException
from fastapi.responses import JSONResponse, StreamingResponse

from ..catalogue import Job
from .deps import check_id, require_read

router = APIRouter(prefix="/api/jobs", tags=["jobs"])
POLL_S = 0.2
HEARTBEAT_S = 15.0


def job_json(job: Job) -> dict:
    """state: queued | running | done | failed; progress: fraction done in [0, 1]; error: one line."""
    return {"id": job.id, "kind": job.kind, "state": job.state, "progress": round(job.progress, 4),
            "message": job.message, "error": job.error, "dataset_id": job.dataset_id,
            "dataset_url": f"/api/datasets/{job.dataset_id}" if job.dataset_id else None,
            "attempts": job.attempts, "created": job.created, "started": job.started,
            "finished": job.finished}


def _job_or_404(state, job_id: str) -> Job:
    check_id(job_id, "job")
    job = state.catalogue.job(job_id)
    if job is None:
        raise HTTPException(404, f"no job {job_id}")
    return job


@router.get("/{job_id}", summary="A job's state, progress and error",
            responses={404: {"description": "no such job"}})
def get_job(job_id: str, state=Depends(require_read)):
    return JSONResponse(job_json(_job_or_404(state, job_id)))


@router.get("/{job_id}/events", summary="The job's state as Server-Sent Events until it ends",
            response_class=StreamingResponse,
            responses={200: {"content": {"text/event-stream": {}}}, 404: {"description": "no such job"},
                       503: {"description": "too many event streams"}})
async def job_events(job_id: str, state=Depends(require_read)):
    _job_or_404(state, job_id)
    if state.event_streams >= state.settings.max_event_streams:
        raise HTTPException(503, f"too many event streams open ({state.event_streams}); poll /api/jobs/{job_id}")

    async def stream():
        state.event_streams += 1
        try:
            last, beat = None, time.monotonic()
            while True:
                job = state.catalogue.job(job_id)
                if job is None:
                    return
                payload = json.dumps(job_json(job))
                if payload != last:
                    last, beat = payload, time.monotonic()
                    yield f"data: {payload}\n\n"  # unnamed: EventSource.onmessage gets each
                    if job.state in ("done", "failed"):
                        return
                elif time.monotonic() - beat > HEARTBEAT_S:
                    beat = time.monotonic()
                    yield ": keep-alive\n\n"
                await asyncio.sleep(POLL_S)
        finally:
            state.event_streams -= 1

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})

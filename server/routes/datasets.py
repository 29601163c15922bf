"""``/api/datasets``: list, one, delete, and the upload that creates one."""
from __future__ import annotations

import asyncio
import math
import os
import unicodedata

from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response
from fastapi.responses import JSONResponse
from starlette.requests import ClientDisconnect

from ingest.crs import from_epsg
from ingest.errors import IngestError

from .. import uploads
from ..catalogue import Dataset, new_id
from .deps import check_id, require_read, require_write

router = APIRouter(prefix="/api/datasets", tags=["datasets"])
MAX_QUEUED = 500
CORS = {"Access-Control-Allow-Origin": "*"}


def dataset_json(state, ds: Dataset) -> dict:
    """A dataset as the API shows it: its metadata.json fields, then state and URLs (relative)."""
    base = f"/api/datasets/{ds.id}"
    folder = state.data_dir / ds.folder if ds.folder and ds.state == "ready" else None
    out = dict(ds.metadata or {})
    out.update({
        "id": ds.id,
        "name": ds.name,
        "state": ds.state,
        "error": ds.error,
        "sample": ds.sample,
        "created": ds.created,
        "source": {"filename": ds.source_name, "kind": ds.source_kind, "bytes": ds.source_bytes},
        "url": base,
        "job_id": ds.job_id,
        "job_url": f"/api/jobs/{ds.job_id}" if ds.job_id else None,
        "tilejson_url": f"{base}/tilejson.json" if folder else None,
        "thumbnail_url": f"{base}/thumbnail.png" if folder and (folder / "thumbnail.png").is_file() else None,
        "export_url": f"{base}/export.usdz" if folder else None,  # made on first request
    })
    archives = folder is not None and (folder / "tiles.pmtiles").is_file()
    out["tile_format"] = ("pmtiles" if archives else "folder") if folder else None
    out["pmtiles_url"] = f"{base}/tiles.pmtiles" if archives else None  # HTTP Range; colours: tiles.color.pmtiles
    out["color_pmtiles_url"] = f"{base}/tiles.color.pmtiles" if archives else None
    return out


def _clean_name(value: str | None) -> str | None:
    """A display name as plain text: control characters dropped, at most 200 characters."""
    if value is None:
        return None
    text = "".join(c for c in value if unicodedata.category(c)[0] != "C").strip()
    return text[:200] or None


MIN_SIDE = {"degree": 1e-8, "metre": 1e-6}  # the smallest extent side, in the extent's units
MAX_PROJECTED = 1e8  # metres from a projected or local frame's origin (the Earth is 2e7 round)
WEB_MERCATOR_HALF = 20037508.342789244


def check_extent(extent: str, extent_crs: int | None) -> list[float]:
    """``west,south,east,north`` of an image upload, checked against its frame: 422 naming the value.

    Geographic (degrees): longitudes in [-180, 180], latitudes in [-90, 90]. Web Mercator: within
    the square of half side 20037508.34 m. Other projected or local frames (metres or feet): within
    1e8 units of the origin. Each side at least 1e-8 degree or 1e-6 unit: smaller extents are
    numerically empty, not terrain.
    """
    shown = repr(extent[:80])
    try:
        values = [float(v) for v in extent.split(",")]
    except ValueError:
        values = []
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise HTTPException(422, f"extent {shown} must be four finite numbers: west,south,east,north")
    west, south, east, north = values
    if not (east > west and north > south):
        raise HTTPException(422, f"extent {shown} must have east > west and north > south")
    system = "local"
    if extent_crs is not None:
        try:
            system = from_epsg(extent_crs).system
        except IngestError as exc:
            raise HTTPException(422, f"extent_crs {extent_crs}: {exc}") from None
    if system == "geographic":
        if not (-180 <= west and east <= 180):
            raise HTTPException(422, f"extent {shown}: longitudes must be within -180..180 degrees "
                                     f"(EPSG:{extent_crs} is geographic)")
        if not (-90 <= south and north <= 90):
            raise HTTPException(422, f"extent {shown}: latitudes must be within -90..90 degrees "
                                     f"(EPSG:{extent_crs} is geographic)")
    else:
        bound = WEB_MERCATOR_HALF if system == "webmercator" else MAX_PROJECTED
        if max(abs(v) for v in values) > bound:
            raise HTTPException(422, f"extent {shown} reaches beyond {bound:g} units from the origin of "
                                     f"{'EPSG:%d' % extent_crs if extent_crs else 'the local frame'}")
    unit = "degree" if system == "geographic" else "metre"
    side = min(east - west, north - south)
    if side < MIN_SIDE[unit] or side < 1e-12 * max(abs(v) for v in values):
        raise HTTPException(422, f"extent {shown} is {side:g} {unit}s across: at least {MIN_SIDE[unit]:g} needed")
    return values


def _read_options(extent: str | None, extent_crs: int | None, height_scale: float | None) -> dict:
    """The reading options of a heightmap image upload, checked (422 naming the bad value)."""
    out: dict = {}
    if extent is not None:
        out["extent"] = check_extent(extent, extent_crs)
    if extent_crs is not None:
        if extent is None:
            try:
                from_epsg(extent_crs)
            except IngestError as exc:
                raise HTTPException(422, f"extent_crs {extent_crs}: {exc}") from None
        out["crs"] = extent_crs
    if height_scale is not None:
        if not math.isfinite(height_scale):
            raise HTTPException(422, f"height_scale {height_scale!r} must be a finite number")
        out["height_scale"] = height_scale
    return out


@router.get("", summary="All datasets")
def list_datasets(state=Depends(require_read)):
    return JSONResponse([dataset_json(state, d) for d in state.catalogue.datasets()], headers=CORS)


@router.get("/{dataset_id}", summary="One dataset: its metadata, state and URLs",
            responses={404: {"description": "no such dataset"}})
def get_dataset(dataset_id: str, state=Depends(require_read)):
    check_id(dataset_id, "dataset")
    ds = state.catalogue.dataset(dataset_id)
    if ds is None or ds.state == "deleted":
        raise HTTPException(404, f"no dataset {dataset_id}")
    return JSONResponse(dataset_json(state, ds), headers=CORS)


@router.delete("/{dataset_id}", status_code=204, summary="Delete a dataset (token)",
               responses={401: {"description": "no token"}, 404: {"description": "no such dataset"},
                          429: {"description": "too many writes"}})
async def delete_dataset(dataset_id: str, state=Depends(require_write)):
    """Everything the dataset owns is gone when this answers: its queued or running jobs stopped,
    its upload, work folders and published folder removed."""
    check_id(dataset_id, "dataset")
    if not await asyncio.to_thread(state.delete_dataset, dataset_id):
        raise HTTPException(404, f"no dataset {dataset_id}")
    return Response(status_code=204)


UPLOAD_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
            "multipart/form-data": {"schema": {
                "type": "object", "required": ["file"],
                "properties": {"file": {"type": "string", "format": "binary"},
                               "name": {"type": "string", "maxLength": 200}}}},
        },
    }
}


@router.post("", status_code=202, summary="Upload an elevation file (token); queues its ingest",
             openapi_extra=UPLOAD_BODY,
             responses={202: {"description": "accepted: the dataset id and its job URL", "links": {
                 "job": {"operationId": "get_job_api_jobs__job_id__get",
                         "parameters": {"job_id": "$response.body#/job_id"}},
                 "events": {"operationId": "job_events_api_jobs__job_id__events_get",
                            "parameters": {"job_id": "$response.body#/job_id"}},
                 "dataset": {"operationId": "get_dataset_api_datasets__dataset_id__get",
                             "parameters": {"dataset_id": "$response.body#/id"}}}},
                        400: {"description": "empty or malformed body"}, 401: {"description": "no token"},
                        413: {"description": "larger than the upload limit"},
                        415: {"description": "not a USGS DEM, GeoTIFF or heightmap image"},
                        422: {"description": "sniffed as supported, but the reader refuses it"},
                        429: {"description": "too many writes"}})
async def upload(request: Request,
                 filename: str | None = Query(None, max_length=255, description="the original file name"),
                 name: str | None = Query(None, max_length=200, description="a display name"),
                 extent: str | None = Query(None, max_length=200, description=(
                     "heightmap images only: west,south,east,north of the image's outer pixel edges, in "
                     "extent_crs units (no extent_crs: metres in a local frame)")),
                 extent_crs: int | None = Query(None, ge=1024, le=999999, description=(
                     "heightmap images only: EPSG code of the extent (4326: degrees)")),
                 height_scale: float | None = Query(None, gt=0, le=1e6, description=(
                     "heightmap images only: metres per stored unit (default 1)")),
                 state=Depends(require_write)):
    options = _read_options(extent, extent_crs, height_scale)
    if len(state.catalogue.jobs("queued")) >= MAX_QUEUED:
        raise HTTPException(503, f"the ingest queue is full ({MAX_QUEUED} jobs); retry later",
                            headers={"Retry-After": "30"})
    dataset_id, job_id = new_id(), new_id()
    try:
        up = await uploads.receive(
            request.stream(), content_type=request.headers.get("content-type"),
            content_length=request.headers.get("content-length"), filename=filename,
            dest_dir=state.data_dir / "uploads", stem=dataset_id,
            max_bytes=state.settings.max_upload_bytes)
    except uploads.UploadError as exc:
        raise HTTPException(exc.status, exc.message) from None
    except ClientDisconnect:
        raise HTTPException(400, "the client went away before the upload was complete") from None
    problem = await state.prober.check(up.path, up.kind, options)
    if problem is not None:
        up.path.unlink(missing_ok=True)
        if "--extent" in problem:  # the reader speaks CLI; say it in this API's terms
            problem = problem.replace("give --extent W S E N", "give ?extent=W,S,E,N (and extent_crs, height_scale)")
        raise HTTPException(422, f"{uploads.KIND_NAMES[up.kind]} that ingest cannot read: {problem}")
    display = _clean_name(name) or _clean_name(up.fields.get("name"))
    if display is None and up.filename:
        display = _clean_name(os.path.splitext(os.path.basename(up.filename.replace("\\", "/")))[0])
    state.catalogue.add_upload(dataset_id=dataset_id, job_id=job_id, name=display or "upload",
                               source_name=_clean_name(up.filename), source_kind=up.kind,
                               source_bytes=up.size, input_rel=f"uploads/{up.path.name}", options=options)
    state.supervisor.wake()
    job_url = f"/api/jobs/{job_id}"
    return JSONResponse(
        {"id": dataset_id, "url": f"/api/datasets/{dataset_id}", "kind": up.kind, "bytes": up.size,
         "job_id": job_id, "job_url": job_url, "events_url": f"{job_url}/events"},
        status_code=202, headers={"Location": job_url})

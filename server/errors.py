"""Errors the operator can act on: every 4xx body is ``{"message": ..., "detail": ...}``."""

from __future__ import annotations

from typing import Any, Iterable

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException


class ApiError(Exception):
    def __init__(self, status: int, message: str, detail: Any = None, headers: dict | None = None):
        super().__init__(message)
        self.status, self.message, self.detail, self.headers = status, message, detail, headers


def not_found(what: str) -> ApiError:
    return ApiError(404, f"{what} not found")


def conflict(message: str, **state) -> ApiError:
    """409: the request is valid but not in the current state, which ``detail`` reports."""
    return ApiError(409, message, state or None)


def _bounds(schema: dict, loc: tuple) -> str | None:
    """"allowed range …" of the field at ``loc`` from a JSON schema, if it has bounds."""
    node = schema
    defs = schema.get("$defs", {})
    for part in loc:
        if isinstance(part, int):
            node = node.get("items", node) if isinstance(node.get("items"), dict) else node
            continue
        props = node.get("properties", {})
        if part not in props:
            return None
        node = props[part]
        if "$ref" in node:
            node = defs.get(node["$ref"].rsplit("/", 1)[-1], node)
    lo = node.get("minimum", node.get("exclusiveMinimum"))
    hi = node.get("maximum", node.get("exclusiveMaximum"))
    if lo is None and hi is None:
        if "enum" in node:
            return "allowed values: " + ", ".join(map(str, node["enum"]))
        return None
    lb = "(" if "exclusiveMinimum" in node else "["
    rb = ")" if "exclusiveMaximum" in node else "]"
    return f"allowed range {lb}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{rb}"


def describe_errors(errors: Iterable[dict], schema: dict | None = None, strip: int = 0) -> tuple[str, list]:
    """One readable sentence plus the structured list, for pydantic errors.

    ``strip`` drops leading loc parts ("body", "params") from the field names shown.
    """
    out, parts = [], []
    for e in errors:
        loc = tuple(e.get("loc", ()))[strip:]
        field = ".".join(str(p) for p in loc) or "body"
        msg = e.get("msg", "invalid")
        rng = _bounds(schema, loc) if schema else None
        text = f"{field}: {msg}" + (f" ({rng})" if rng else "")
        parts.append(text)
        item = {"field": field, "msg": msg, "type": e.get("type")}
        if rng:
            item["allowed"] = rng
        if "input" in e and isinstance(e["input"], (int, float, str, bool, type(None))):
            item["input"] = e["input"]
        out.append(item)
    return "; ".join(parts) or "invalid request", out


def validation_error(exc: ValidationError, model: type[BaseModel] | None = None, prefix: str = "") -> ApiError:
    schema = model.model_json_schema() if model is not None else None
    msg, detail = describe_errors(exc.errors(include_url=False), schema)
    for d in detail:
        d["field"] = prefix + d["field"]
    if prefix:
        msg = "; ".join(prefix + p for p in msg.split("; "))
    return ApiError(422, msg, detail)


def install(app: FastAPI) -> None:
    @app.exception_handler(ApiError)
    async def _api(_req: Request, exc: ApiError):
        return JSONResponse({"message": exc.message, "detail": exc.detail}, exc.status, headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _invalid(_req: Request, exc: RequestValidationError):
        errs = list(exc.errors())
        if any(e.get("type") == "json_invalid" for e in errs):
            e = next(e for e in errs if e.get("type") == "json_invalid")
            ctx = e.get("ctx", {})
            return JSONResponse({"message": f"malformed JSON: {ctx.get('error', 'cannot parse the body')}",
                                 "detail": [{"field": "body", "msg": "malformed JSON", "type": "json_invalid"}]},
                                422)
        # "body"/"query"/"path" is noise for the operator; keep the field path itself
        cleaned = [{**e, "loc": tuple(e.get("loc", ()))[1:] or e.get("loc", ())} for e in errs]
        msg, detail = describe_errors(cleaned)
        return JSONResponse({"message": msg, "detail": detail}, 422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_req: Request, exc: StarletteHTTPException):
        return JSONResponse({"message": str(exc.detail), "detail": None}, exc.status_code,
                            headers=getattr(exc, "headers", None))

"""The prediction service behind ``ratheal serve``: an HTTP API and a web page.

Modules, one job each: :mod:`.holder` (the model that answers, hot-swapped when the model
store's ``current`` pointer changes), :mod:`.validation` (query parameters and request bodies
to validated inputs, with the CLI's error wording), :mod:`.answers` (predictions as JSON and
CSV payloads), :mod:`.cache` (a served model's answers to repeated queries), :mod:`.page` (the
HTML page with its server-rendered SVG plot), :mod:`.app` (the ASGI application and its
routes). Needs the ``serve`` extra (FastAPI, uvicorn, orjson); see ``docs/SERVE.md``.
"""

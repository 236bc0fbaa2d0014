"""The page on the phone: live state of a recording or a localization over HTTP.

- :mod:`edge.serve.state` — the live values, versioned, shared between threads;
- :mod:`edge.serve.schema` — the JSON schema of the API (published at ``/api/schema``);
- :mod:`edge.serve.page` — the one page (HTML, CSS and script inline);
- :mod:`edge.serve.server` — the HTTP server: token on every request, nothing but the API;
- :mod:`edge.serve.panels` — what ``edge record`` and ``edge localize`` feed it.

Standard library only (``http.server``); OpenCV encodes the thumbnail when one is asked for.
"""

"""A live page of a running swarm (``splitinfer launch --dashboard``, ``splitinfer bench --dashboard``).

- :mod:`splitinfer.dashboard.feed`: the coordinator's events (its ``Hooks``) as a log of JSON events;
- :mod:`splitinfer.dashboard.server`: aiohttp in a background thread, the page and the log as
  server-sent events;
- :mod:`splitinfer.dashboard.option`: the ``--dashboard`` option and the page's life around a run;
- ``static/``: the page (HTML, CSS and its script, hand-written SVG, nothing fetched from elsewhere).

aiohttp is an optional extra: ``pip install 'splitinfer[dashboard]'``.
"""

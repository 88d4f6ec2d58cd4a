"""The web console: calibrate, watch and trim from a browser, served by the daemon itself.

:class:`~handeyed.console.server.Console` is an aiohttp application on the daemon's event loop
(no second process). Its HTTP/WebSocket API (docs/console.md) is an adapter over the control
service, as the Zenoh queryables are; the pages (``static/``: plain HTML, CSS and JavaScript,
no build step, nothing fetched at run time) use nothing else. :mod:`.security` keeps it to
the configured host, origin and token; :mod:`.stream` fans the stream out to WebSocket clients
without ever slowing the daemon. The prompts it shows (a pose's picture, a segment's
animation) come from calibration mode (:mod:`handeyed.calibration.prompts`), drawn by the one
renderer.
"""

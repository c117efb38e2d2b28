"""The dashboard as web pages served by the service: fleet overview, one page per GPU, tiers.

Every number on a page comes from the document `service.dashboard.build` returns (the one behind
`GET /v1/dashboard`), turned into the pages' view model by `view.py`; charts are SVG drawn on the
server (`svg.py`), tables work without JavaScript, and one small script (`static/dashboard.js`)
adds in-place sorting. `pages.py` is the router the app mounts; `auth.py` the pages' token check.
"""

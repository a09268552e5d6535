"""The browser viewer: ``imurig view`` serves a three.js page, ``imurig render`` draws it in
headless Chromium to PNG, GIF or MP4.

* :mod:`.server` the HTTP server (standard library; serves only the page, three.js and the
  files named on the command line);
* :mod:`.scene` what the page shows (``/config.json``): models, sensors, errors;
* :mod:`.render` drives headless Chromium over the DevTools protocol;
* ``index.html``, ``viewer.js``, ``viewer.css``: the page (plain ES module, no build step).
"""

"""Image pipeline for camera-type sensors (real star cameras, a simulated sensor's image mode).

A library plugin: it registers no hooks; sensor plugins that read images (``sky`` today) import it as
``metrostand.plugins.imaging``. It lives outside core so that core holds no image, star or pixel concept.

Modules, in pipeline order (all work in pixels, origin at the *centre* of the top-left pixel, u along
columns, v along rows — OpenCV's convention):

- :mod:`.image`: read 8/16-bit frames (N-bit data in 16-bit words), saturation level.
- :mod:`.background`: robust background map and per-pixel noise (sigma-clipped mesh, MAD).
- :mod:`.hotpixels`: pixels that are bright in several frames at the same place.
- :mod:`.detect`: matched-filter detection with OpenCV connected components, single-pixel rejection.
- :mod:`.centroid`: intensity-weighted centroid on a grown component, pixel-integrated Gaussian PSF fit,
  per-star uncertainties.
- :mod:`.pipeline`: the steps above for one frame, as a table of stars.

cv2 and tifffile are imported inside functions.
"""

"""The rendering half: from an analysis to a contact sheet, a gallery card, a preview.

A sheet is made in steps, one module each (:func:`kaihara_kf.render.sheet.render_sheet`
runs them in order):

``plan``      which frames go in which tile, the posed figures, the framing
``camera``    the viewpoint rule and the shared-scale orthographic framing (used by plan)
``figures``   capsule figures from poses, and the tessellation a scale needs (used by plan)
``atlas``     every tile drawn in one renderer call
``backend``   the renderers behind one protocol: OSMesa, EGL (pyrender) and a fake for tests
``floor``     floor height, contact shadows and the floor grid
``compose``   floor under, figure over: finished tile pictures
``page``      the page layout and everything drawn as text: header, captions, badges, then painting
``labels``    fonts, text widths, fitting and wrapping, counts in words (used by page and plot)
``plot``      the score plot (drawn by page)
``png``       PNG bytes
``sheet``     the sheet's input and result, and :func:`~kaihara_kf.render.sheet.render_sheet`

Around it: ``scenes`` (the TOML presets), ``preview`` (the gallery's card and
animated preview) and ``thumbnails`` (the ``thumbnail`` command for CI).

Nothing here is imported by ``import kaihara_kf``; each module imports trimesh,
pyrender or Pillow only where it needs them.
"""

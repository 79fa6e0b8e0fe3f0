"""The rendering half: camera, figures, backend, sheet, previews and thumbnails.

Nothing here is imported by ``import kaihara_kf``; each module imports trimesh,
pyrender or Pillow only where it needs them.
"""

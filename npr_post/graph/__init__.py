"""The pipeline graph: node declarations' types, pipeline files, validation, ordering and
lifetimes. Plain Python: never imports moderngl or cv2 (an import contract checks it)."""

"""Files: atomic writes (``fsio``) and results on disk (``results``)."""

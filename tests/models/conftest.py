"""Shared by the models tests: this folder's factory modules (``trav_factories``).

With no ``__init__.py`` here, pytest puts the folder of a conftest on ``sys.path``, so the
tests in ``trav/`` import ``trav_factories`` as those beside it do.
"""

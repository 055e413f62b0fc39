"""The files that ship with topomap, installed as the package ``topomap_data``.

Robot configs (``robots/``), pre-trained backbones (``backbones/``), trained models
(``models/``) and the sample site (``sample/``); ``topomap.resources.data_file`` finds them.
"""

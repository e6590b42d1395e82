"""The FMU importer: plants the master can step, the ``Plant`` protocol and its implementations.

``fmi_plant.FmiPlant`` steps any FMI 2.0 or 3.0 co-simulation FMU read from its model description plus a small
mapping file (``mapping.py``) through ``fmi.FmiInstance`` (the FMI binding); ``reference.CasadiPlant`` steps the
multirotor model in-process from its CasADi functions. ``build.build_plant`` picks and configures one for a
scenario (the multirotor's parameters from ``cosim.config.fmu_parameters``). Outside this package a plant is
used through ``protocol`` only; the exporter (``cosim.fmu``) imports nothing of it.
"""

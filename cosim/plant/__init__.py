"""Plants the master can step: the ``Plant`` protocol and its implementations.

``fmi2.FmuPlant`` steps any FMI 2 co-simulation FMU read from its model description plus a small mapping file
(``mapping.py``); ``reference.CasadiPlant`` steps the multirotor model in-process from its CasADi functions.
``build.build_plant`` picks and configures one for a scenario.
"""

"""Studies and tools built on ``simulate`` and the event table, one module each:

- :mod:`.fidelity`: single impacts of a backend against the exact impact law; starts on the
  reference's attractor;
- :mod:`.cases`: the hard-case suite (``models/hard_cases.toml``) and its physics checks;
- :mod:`.bench`: PyBullet speed against error, the default rule;
- :mod:`.calibrate`: Table 1 as an inverse problem (paper numbers or a camera CSV);
- :mod:`.rotation`: the rotating sphere against the paper's mass point;
- :mod:`.conveyor`: the classical conveyor design rule against real particles and the engines;
- :mod:`.beds`: beds of many grains against the single particle and the inelastic mass point;
- :mod:`.sweep`: resumable parameter sweeps on a process pool or a Dask cluster;
- :mod:`.plans`: the quick / full plan pair every study offers.

They read backends only through the registry (:mod:`bullet_salt.backends`; the engines'
still-plate probes of :mod:`.cases.probes` and the bench's settings are the exceptions, by their nature) and
write files through :mod:`bullet_salt.io`; the command line (:mod:`bullet_salt.cli`) calls them.
"""

__all__ = []

"""Simulation backends. Each module exposes ``run(scene, starts, n_bounces, t_end, skip, **options)``
returning an event table built with :func:`bullet_salt.events.build_table`."""

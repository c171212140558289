"""scenegen's application floor: the workflows over the records, and the ``scenegen`` command.

Above :mod:`scenegen`'s records and files and above :mod:`viewer`, which reads those records; nothing below
imports this package (``docs/layout.md``; checked by ``tests/test_layout.py``):

- :mod:`scenegen.app.seeds`: the seed plan, every random stream of a scene, named;
- :mod:`scenegen.app.pipeline`: one scene from a request (load, place, sample grasps, cull);
- :mod:`scenegen.app.views`: cameras around a scene, rendered into view files;
- :mod:`scenegen.app.dataset`: dataset generation (resumable, parallel);
- :mod:`scenegen.app.executors`: local processes or Dask;
- :mod:`scenegen.app.labelling`: grasp files labelled by the simulator, chunk by chunk, resumable;
- :mod:`scenegen.app.calibrate`: label calibration's workflow (fit a model on reference files, apply one);
- :mod:`scenegen.app.cgn`: the Contact-GraspNet export;
- :mod:`scenegen.app.stats`: dataset statistics;
- :mod:`scenegen.app.cli`: the ``scenegen`` command.
"""

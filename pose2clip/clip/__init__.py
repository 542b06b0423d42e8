"""The one place open_clip is loaded: options, the model factory, preprocessing, unit features.

- :mod:`pose2clip.clip.options`: ``ClipOptions`` (the ``--clip-*`` flags), the default model and
  weights tag, ``RANDOM``; no torch.
- :mod:`pose2clip.clip.factory`: ``load_clip`` (model name or config JSON, weights tag, local
  file or seeded random weights -> a :class:`LoadedClip`: model, tokenizer, preprocessing,
  input size, provenance) and ``unit_rows``.
- :mod:`pose2clip.clip.preprocess`: open_clip's standard image transform on whole batches on
  the device, bit for bit (its bicubic resize included).

The render's image tower (``pose2clip.render.clip_encoder``), the text tower
(``pose2clip.model.text``), the evaluation's shared CLIP and grove_rl's R_V all build on it;
it imports none of them.
"""

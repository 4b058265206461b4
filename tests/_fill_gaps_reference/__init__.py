"""``fill_gaps`` as it was before it was vectorised further (frozen copies of ``memory.py``,
``memory_kalman.py`` and ``memory_noise.py``): the slow reference of ``test_model_memory_fast``."""

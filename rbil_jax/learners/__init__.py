"""Learners: each one file with the same shape, ``make_train(config, env, params)`` returning a
trainer whose ``train(key)`` is jittable and vmappable over seeds."""

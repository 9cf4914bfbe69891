"""Navigating with a trained run: the hierarchical navigator (localize, plan, follow),
trajectory tracking, the field's metrics, the episode sets and the evaluation oracles. Used by
evaluation, research and the Gymnasium env; never by a service."""

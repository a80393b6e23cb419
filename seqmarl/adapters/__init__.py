"""Adapters that feed other multi-agent simulators into seqmarl's sequential envs."""

"""Policies: tactics, drone actor/critic, experts and the HITL learner of the paper."""

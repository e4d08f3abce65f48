"""The outcomes a task ends an episode in: each episode's metrics hold the share of its tasks in
each (`share_<outcome>`, summing to 1). A constant alone, so that what reads the shares (the
figures' losses panel) needs none of the simulator that counts them (lain.env)."""
from __future__ import annotations

OUTCOMES = ("succeeded", "late", "rejected", "expired_unserved", "expired_waiting", "pending")

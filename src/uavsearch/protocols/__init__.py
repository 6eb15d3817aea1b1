"""The protocols a brain runs, as sans-IO state machines: the messages they exchange (`messages`),
Distributed Selective Flooding (`dsf`: the paper's Algorithm 2; `robust_dsf`: acknowledged),
responsibility-region negotiation (`region`: the request set, tie-break and the cell transition
table; `handoff`: the robust hand-off), the succession of a UAV gone for good (`succession`) and
the retransmission schedule they share (`retry`)."""

"""The agents: one OS process per camera (thesis figure 4.4) and their parts: lifecycle and liveness,
knowledge base, mental model of the others, action history, decisions, settling; camera and search agents."""

"""Classical references and teachers: IK (oracle coordinator, segment tracking, the batched expert), FABRIK."""

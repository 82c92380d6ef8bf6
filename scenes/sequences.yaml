# Named domain orders (the paper's five; DESIGN.md). Every domain needs a spec here.
orders:
  default: [Home, BigOffice-2, BigOffice-3, Hallway, MeetingRoom, SmallOffice]
  complexity-up: [Hallway, SmallOffice, MeetingRoom, BigOffice-3, BigOffice-2, Home]
  complexity-down: [Home, BigOffice-2, BigOffice-3, MeetingRoom, SmallOffice, Hallway]
  contrast-a: [BigOffice-3, SmallOffice, Home, Hallway, MeetingRoom, BigOffice-2]
  contrast-b: [MeetingRoom, Home, Hallway, BigOffice-2, SmallOffice, BigOffice-3]

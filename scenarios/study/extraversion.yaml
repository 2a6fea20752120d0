# Personality block (Extraversion). Format: docs/STUDY.md.
name: extraversion
kind: personality
trait: extraversion
topic: meeting new people
description: One robot at extraversion 5, the other at 1, every other trait 3; the user talks about meeting new people.
# guided: each robot's reply is decoded against its reading under the mirror personality's prompt
# (planner.persona_guidance, docs/ARCHITECTURE.md); unguided: the prompt alone. Same scripts, same models.
conditions:
  guided: {planner: {persona_guidance: 1.0}}
  unguided: {planner: {persona_guidance: 0.0}}
pools:
  name: [Maya, Leo, Priya, Tom, Sofia, Kenji, Amara, Lucas, Elena, Omar, Hannah, Diego, Yuki, Ruth, Zara, Felix]
  place: [a new city, a new job, a new school, a new neighbourhood, a language course, a sports club]
  event: [a networking evening, a welcome party, a board game night, a community barbecue]
turns:
  - ["Hi {a} and {b}, I'm {name}. I just moved to {place} and don't know anyone. How do I meet people?",
     "{a}, {b}, I'm {name}. I started at {place} and I'd like to make friends. Any ideas?"]
  - ["{a} and {b}, there's {event} this weekend. Would you go?",
     "{b} and {a}, I was invited to {event}. Would you enjoy that?"]
  - ["{a}, {b}, do you like talking to strangers?",
     "{b}, {a}, how do you feel in a big crowd of people you don't know?"]
  - ["Thanks {a} and {b}. What would you do on a free evening?",
     "{a} and {b}, last one: a quiet night in or a night out with friends?"]

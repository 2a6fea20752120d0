name: demo
description: >
  A six-turn conversation with both robots: greetings, direct address by name (also misspelled,
  as speech recognition would write it), a question for both, and a line between the user and
  nobody in particular. Used by the README demo and the integration tests.
sessions:
  - user_id: alex
    turns:
      - say: "Hi Nova! Nice to meet you."
        addressed: [Nova]
        expect: [Nova]
      - say: "Orion, what do you like to do on weekends?"
        addressed: [Orion]
        expect: [Orion]
      - say: "What do you both think about learning to paint?"
        addressed: [Nova, Orion]
        expect: [Nova, Orion]
      - say: "Nover, can you show me a wave?"
        addressed: [Nova]
        expect: [Nova]
      - say: "Orian, do you agree with Nova?"
        addressed: [Orion]
        expect: [Orion]
      - say: "Thanks, everyone. See you tomorrow!"
        addressed: [Nova, Orion]
        expect: [Nova, Orion]

# The listener checks' memory block: kinds of preference and fact beyond the study's memory block (pets,
# family, home town, work, allergies, teams, ...), each stated in one session and asked about in the next.
# Format: docs/STUDY.md. Run: m2hri study run --block scenarios/listener/memory.yaml --config configs/workstation.toml
name: listener_memory
kind: memory
description: Facts of other kinds than the study's memory block, told in session 1 and asked about in session 2.
conditions:
  memory_on: {memory: {long_term: true}}
  memory_off: {memory: {long_term: false}}
pools:
  name: [Marta, Omar, Ines, Tomas, Yuki, Dara, Finn, Priya, Lena, Kofi, Sara, Ben, Aiko, Noor, Pavel, Greta]
required: []
extra: 2
categories:
  pet:
    values: [[Mochi], [Pepper], [Biscuit], [Luna], [Waffles], [Ziggy]]
    state: ["My cat is called {value}.", "I have a dog named {value}.", "Our rabbit's name is {value}."]
    ask: ["What's my pet called?", "Do you remember my pet's name?"]
  hometown:
    values: [[Lisbon], [Krakow, Kraków], [Nairobi], [Osaka], [Glasgow], [Valparaiso, Valparaíso]]
    state: ["I grew up in {value}.", "I'm originally from {value}.", "{Value} is where I was born and raised."]
    ask: ["Where did I grow up?", "Do you remember where I'm from?"]
  job:
    values: [[nurse], [carpenter], [pilot], [librarian], [architect], [baker]]
    state: ["I work as a {value}.", "I'm a {value} by profession."]
    ask: ["Do you remember what my job is?", "What do I do for a living?"]
  sibling:
    values: [[Klara], [Kwame], [Ingrid], [Mateus], [Sunita], [Rory]]
    state: ["My sister's name is {value}.", "My brother {value} lives nearby."]
    ask: ["What's my sibling called?", "Do you remember my sibling's name?"]
  allergy:
    values: [[peanuts, peanut], [shellfish], [cats, cat], [pollen], [strawberries, strawberry], [gluten]]
    state: ["I'm allergic to {value}.", "I have an allergy to {value}."]
    ask: ["What am I allergic to?", "Is there anything I should avoid because of an allergy?"]
  writer:
    values: [[Terry Pratchett, Pratchett], [Toni Morrison, Morrison], [Haruki Murakami, Murakami],
             [Ursula Le Guin, Le Guin], [Jane Austen, Austen], [Chinua Achebe, Achebe]]
    state: ["My favourite writer is {value}.", "I read everything by {value}."]
    ask: ["Who is my favourite author?", "Which writer should I read next, do you think?"]
  season:
    values: [[summer], [autumn, fall], [winter], [spring]]
    state: ["{Value} is my favourite season.", "I love {value} more than any other season."]
    ask: ["Which season do I like best?", "When would be the best time of year for my holiday?"]
  dessert:
    values: [[baklava], [tiramisu], [cheesecake], [mochi ice cream, mochi], [apple pie], [churros]]
    state: ["For dessert I always go for {value}.", "My favourite dessert is {value}."]
    ask: ["What dessert should I order tonight?", "Which dessert do I love?"]
  team:
    values: [[Celtic], [Boca Juniors, Boca], [the Lakers, Lakers], [Ajax], [the All Blacks, All Blacks], [Benfica]]
    state: ["I support {value}.", "My team is {value}, I never miss a match."]
    ask: ["What team do I support?", "Which team should we cheer for at the weekend?"]
  instrument:
    values: [[cello], [trumpet], [ukulele], [drums, drum], [harp], [accordion]]
    state: ["I play the {value}.", "I've been learning the {value} for years."]
    ask: ["Which instrument do I play?", "What should I practise this evening?"]
  language:
    values: [[Portuguese], [Japanese], [Swahili], [Welsh], [Korean], [Italian]]
    state: ["I'm learning {value} at the moment.", "I take {value} lessons twice a week."]
    ask: ["Which language am I learning?", "Do you remember what language I'm studying?"]
  car:
    values: [[Volvo], [Fiat], [Tesla], [Land Rover], [Mini], [Subaru]]
    state: ["I drive an old {value}.", "My car is a {value}."]
    ask: ["What car do I drive?", "Do you remember what car I have?"]

; Fault: the goal uses the predicate 'stacked', which the domain does not declare.
(define (problem undefined-predicate)
  (:domain rlgp-mobile-manipulation)
  (:objects box1 box2 - movable table1 - table)
  (:init (handempty) (on box1 table1) (on box2 table1))
  (:goal (stacked box1 box2)))

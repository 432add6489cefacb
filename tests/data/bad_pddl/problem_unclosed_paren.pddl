; Fault: the :objects list is never closed.
(define (problem unclosed-paren)
  (:domain rlgp-mobile-manipulation)
  (:objects box1 - movable table1 - table
  (:init (handempty) (on box1 table1))
  (:goal (holding box1)))

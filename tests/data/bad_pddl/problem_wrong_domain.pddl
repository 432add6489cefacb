; Fault: the problem is written for another domain.
(define (problem wrong-domain)
  (:domain blocksworld)
  (:objects box1 - movable table1 - table)
  (:init (handempty) (on box1 table1))
  (:goal (holding box1)))
